"""The parameter layout: the ordered blocks of a problem and the flat vector they make.

:class:`ParameterLayout` is the only place that knows where a block's parameters sit in the
flat vector (:attr:`ParameterLayout.slices`); everything else asks it by block name, role or
kind. A :class:`~kalibrot_pin.problem.state.CalibrationState` holds one value per block.
"""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any, Protocol, TypeVar

import numpy as np
from numpy.typing import NDArray

from kalibrot_pin.exceptions import ProblemError
from kalibrot_pin.problem.blocks import ANGLE, ParameterBlock

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]


class StateLike(Protocol):
    """A value per block (:class:`~kalibrot_pin.problem.state.CalibrationState`)."""

    @property
    def values(self) -> Mapping[str, Any]:
        """Block name -> value."""

    def with_values(self: S, values: Mapping[str, Any]) -> S:
        """A state of the same layout with other values."""


S = TypeVar("S", bound=StateLike)


@dataclass(frozen=True, eq=False)
class ParameterLayout:
    """Ordered parameter blocks and the flat parameter vector they form (immutable).

    Attributes:
        blocks: The blocks, in the order of the flat vector.
    """

    blocks: tuple[ParameterBlock, ...]

    def __post_init__(self) -> None:
        seen: set[str] = set()
        for b in self.blocks:
            if b.name in seen:
                raise ProblemError(f"two parameter blocks are named {b.name!r}")
            seen.add(b.name)
        names = self.names
        if len(set(names)) != len(names):
            dup = sorted({n for n in names if names.count(n) > 1})
            raise ProblemError(f"parameter names must be unique; repeated: {dup}")

    # ------------------------------------------------------------------ structure
    def __iter__(self) -> Iterator[ParameterBlock]:
        return iter(self.blocks)

    def __contains__(self, name: object) -> bool:
        return name in self._by_name

    def __getitem__(self, name: str) -> ParameterBlock:
        try:
            return self._by_name[name]
        except KeyError:
            raise ProblemError(
                f"no parameter block {name!r}; blocks are {[b.name for b in self.blocks]}"
            ) from None

    @cached_property
    def _by_name(self) -> dict[str, ParameterBlock]:
        return {b.name: b for b in self.blocks}

    @cached_property
    def slices(self) -> dict[str, slice]:
        """Block name -> its slice of the flat vector."""
        out, o = {}, 0
        for b in self.blocks:
            out[b.name] = slice(o, o + b.size)
            o += b.size
        return out

    @property
    def size(self) -> int:
        """Number of parameters N."""
        return sum(b.size for b in self.blocks)

    @cached_property
    def names(self) -> tuple[str, ...]:
        """All parameter names, in order."""
        return tuple(n for b in self.blocks for n in b.names)

    @cached_property
    def units(self) -> tuple[str, ...]:
        """Unit of each parameter (``"m"`` or ``"rad"``)."""
        return tuple(u for b in self.blocks for u in b.units)

    @cached_property
    def owners(self) -> tuple[str, ...]:
        """Per parameter, the joint or object it belongs to."""
        return tuple(o for b in self.blocks for o in b.owners())

    @cached_property
    def block_names(self) -> tuple[str, ...]:
        """Per parameter, the name of its block."""
        return tuple(b.name for b in self.blocks for _ in range(b.size))

    @cached_property
    def additive(self) -> BoolArray:
        """Mask (N,) of additive coordinates (the values themselves; box bounds apply)."""
        return np.array([b.additive for b in self.blocks for _ in range(b.size)], dtype=bool)

    @cached_property
    def angles(self) -> BoolArray:
        """Mask (N,) of the parameters in radians."""
        return np.array([u == ANGLE for u in self.units], dtype=bool)

    def index(self, name: str) -> int:
        """Position of parameter ``name`` in the flat vector."""
        try:
            return self.names.index(name)
        except ValueError:
            raise ProblemError(
                f"unknown parameter {name!r}; parameters are {list(self.names)}"
            ) from None

    def mask(
        self,
        *,
        blocks: Iterable[str] | None = None,
        roles: Iterable[str] | None = None,
        kinds: Iterable[str] | None = None,
    ) -> BoolArray:
        """Mask (N,) of the parameters of the blocks selected by name, role and/or kind."""
        wanted = _Selection.of(blocks, roles, kinds)
        out = np.zeros(self.size, dtype=bool)
        for b in self.blocks:
            if wanted.holds(b):
                out[self.slices[b.name]] = True
        return out

    def select(
        self, *, roles: Iterable[str] | None = None, kinds: Iterable[str] | None = None
    ) -> tuple[ParameterBlock, ...]:
        """The blocks of the given roles and/or kinds, in order."""
        wanted = _Selection.of(None, roles, kinds)
        return tuple(b for b in self.blocks if wanted.holds(b))

    # ------------------------------------------------------------------ values
    def coordinates(self, state: StateLike) -> FloatArray:
        """Flat coordinates (N,) of a state, in the order of :attr:`names`."""
        if not self.blocks:
            return np.zeros(0)
        return np.concatenate([b.coordinates(state.values[b.name]) for b in self.blocks])

    def retract(self, state: S, delta: FloatArray) -> S:
        """The state moved by a full-length step ``delta`` (N,), block by block."""
        values = dict(state.values)
        for b in self.blocks:
            values[b.name] = b.retract(values[b.name], delta[self.slices[b.name]])
        return state.with_values(values)

    def with_coordinates(
        self,
        state: S,
        coords: FloatArray,
        columns: Sequence[int] | NDArray[np.int64],
    ) -> S:
        """The state with the coordinates at ``columns`` set to ``coords[columns]`` (N,)."""
        which = np.zeros(self.size, dtype=bool)
        which[np.asarray(columns, dtype=np.int64)] = True
        values = dict(state.values)
        changed = False
        for b in self.blocks:
            sl = self.slices[b.name]
            if np.any(which[sl]):
                values[b.name] = b.from_coordinates(values[b.name], coords[sl], which[sl])
                changed = True
        return state.with_values(values) if changed else state

    def coordinate_jacobian(self, state: StateLike) -> FloatArray:
        """Block-diagonal derivative (N, N) of the coordinates with respect to a step."""
        out = np.zeros((self.size, self.size))
        for b in self.blocks:
            sl = self.slices[b.name]
            out[sl, sl] = b.coordinate_jacobian(state.values[b.name])
        return out

    def default_bounds(self, state: StateLike) -> tuple[FloatArray, FloatArray]:
        """Default bounds (lower, upper), each (N,), around the values of ``state``."""
        lo, hi = [], []
        for b in self.blocks:
            lb, ub = b.default_bounds(state.values[b.name])
            lo.append(lb)
            hi.append(ub)
        if not lo:
            return np.zeros(0), np.zeros(0)
        return np.concatenate(lo), np.concatenate(hi)

    def scales(self) -> FloatArray:
        """Plausible range (N,) of each parameter where no finite bound is given [m or rad]."""
        if not self.blocks:
            return np.zeros(0)
        return np.concatenate([b.scales() for b in self.blocks])


@dataclass(frozen=True)
class _Selection:
    """Blocks selected by name, role and kind (None: any)."""

    names: frozenset[str] | None
    roles: frozenset[str] | None
    kinds: frozenset[str] | None

    @classmethod
    def of(
        cls,
        names: Iterable[str] | None,
        roles: Iterable[str] | None,
        kinds: Iterable[str] | None,
    ) -> _Selection:
        """The selection of the given names, roles and kinds."""
        return cls(*(None if x is None else frozenset(x) for x in (names, roles, kinds)))

    def holds(self, b: ParameterBlock) -> bool:
        """Whether block ``b`` is selected (its name, role and kind all selected)."""
        return (
            (self.names is None or b.name in self.names)
            and (self.roles is None or b.role in self.roles)
            and (self.kinds is None or b.kind in self.kinds)
        )


__all__ = ["ParameterLayout"]
