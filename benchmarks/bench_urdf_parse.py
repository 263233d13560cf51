"""Benchmark: URDF parsing and URDF -> DH time against the number of links (linear growth).

Generates chains of N links (a 6-joint arm followed by N - 7 fixed links, each link with a
visual box, as a robot with many sensor, cable or marker frames would have) and times, in the
same run:

* ``parse``: :func:`kalibrot_pin.urdf.parse_urdf` of the text;
* ``dh``: :func:`kalibrot_pin.urdf.dh_from_urdf` from the text to the last link (one parse
  plus the walk down all N - 1 joints and the DH fit);
* ``xml``: ``xml.etree.ElementTree.fromstring`` of the same text, the baseline: what any
  parser must spend; ``xml_nogc`` the same with the cyclic garbage collector paused, as
  ``parse_urdf`` does (the collector rescans the growing element tree: about 3x the time at
  280,000 links).

Reports seconds (best of ``--repeat``), microseconds per link, ``parse / xml_nogc`` (flat
when the package adds linear work to the XML parser's) and the **growth per 10x links**,
``(t2 / t1) ** (1 / log10(N2 / N1))`` between consecutive sizes: 10 means linear, 100
quadratic. Usage::

    python benchmarks/bench_urdf_parse.py [--sizes 1000 10000 100000 280000] [--json out.json]
"""

from __future__ import annotations

import argparse
import gc
import json
import math
import time
import xml.etree.ElementTree as ET

from kalibrot_pin.urdf import dh_from_urdf, parse_urdf

MOVING = 6


def chain_urdf(n_links: int) -> str:
    """URDF text of a chain of ``n_links`` links: ``MOVING`` revolute joints, then fixed."""
    out = ['<?xml version="1.0"?>', '<robot name="long_chain">', '  <link name="link_0"/>']
    for i in range(1, n_links):
        if i <= MOVING:
            rpy = f"0 {0.3 if i % 2 else -0.2} 0.1"
            joint = (
                f'  <joint name="joint_{i}" type="revolute">\n'
                f'    <parent link="link_{i - 1}"/>\n    <child link="link_{i}"/>\n'
                f'    <origin xyz="0.1 0 0.05" rpy="{rpy}"/>\n    <axis xyz="0 0 1"/>\n'
                f'    <limit lower="-3" upper="3" effort="10" velocity="1"/>\n  </joint>'
            )
        else:
            joint = (
                f'  <joint name="joint_{i}" type="fixed">\n'
                f'    <parent link="link_{i - 1}"/>\n    <child link="link_{i}"/>\n'
                f'    <origin xyz="0 0 1e-6" rpy="0 0 0"/>\n  </joint>'
            )
        out.append(joint)
        out.append(
            f'  <link name="link_{i}">\n    <visual><geometry><box size="0.01 0.01 0.01"/>'
            "</geometry></visual>\n  </link>"
        )
    out.append("</robot>")
    return "\n".join(out) + "\n"


def _without_gc(fn, *args):
    gc.disable()
    try:
        return fn(*args)
    finally:
        gc.enable()


def best(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def growth(sizes: list[int], seconds: list[float]) -> list[float | None]:
    """Growth factor per 10x links between consecutive sizes (10 = linear, 100 = quadratic)."""
    out: list[float | None] = [None]
    for k in range(1, len(sizes)):
        decades = math.log10(sizes[k] / sizes[k - 1])
        out.append((seconds[k] / seconds[k - 1]) ** (1.0 / decades))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[1000, 10000, 100000, 280000])
    ap.add_argument("--repeat", type=int, default=3, help="best of R runs (default 3)")
    ap.add_argument("--json", metavar="FILE", help="also write the figures here")
    args = ap.parse_args()
    sizes = sorted(args.sizes)
    rows = []
    for n in sizes:
        text = chain_urdf(n)
        repeat = args.repeat if n <= 100_000 else 1
        row = {"links": n, "megabytes": len(text) / 1e6}
        row["xml"] = best(lambda t=text: ET.fromstring(t), repeat)
        row["xml_nogc"] = best(lambda t=text: _without_gc(ET.fromstring, t), repeat)
        row["parse"] = best(lambda t=text: parse_urdf(t), repeat)
        row["dh"] = best(lambda t=text, n=n: dh_from_urdf(t, f"link_{n - 1}"), repeat)
        rows.append(row)
        print(
            f"{n:>8} links ({row['megabytes']:.1f} MB): xml {row['xml']:.3f} s (gc paused "
            f"{row['xml_nogc']:.3f} s), parse {row['parse']:.3f} s, dh {row['dh']:.3f} s",
            flush=True,
        )
    print()
    # parse/xml: against the XML parser with the collector paused
    print(f"{'links':>8} {'parse s':>9} {'us/link':>8} {'x/10x':>6} {'dh s':>8} {'x/10x':>6} "
          f"{'parse/xml':>9}")  # fmt: skip
    g_parse = growth(sizes, [r["parse"] for r in rows])
    g_dh = growth(sizes, [r["dh"] for r in rows])
    for r, gp, gd in zip(rows, g_parse, g_dh, strict=True):
        r["parse_growth_per_10x"], r["dh_growth_per_10x"] = gp, gd
        fp = "-" if gp is None else f"{gp:.1f}"
        fd = "-" if gd is None else f"{gd:.1f}"
        print(
            f"{r['links']:>8} {r['parse']:>9.3f} {1e6 * r['parse'] / r['links']:>8.1f} {fp:>6} "
            f"{r['dh']:>8.3f} {fd:>6} {r['parse'] / r['xml_nogc']:>9.1f}"
        )
    print("growth per 10x links: 10 = linear, 100 = quadratic")
    if args.json:
        with open(args.json, "w", encoding="utf-8") as f:
            json.dump({"rows": rows}, f, indent=1)


if __name__ == "__main__":
    main()
