"""`kalibrot-pin datasets check FLEET` validates a fleet folder, its robots' campaigns included."""

from __future__ import annotations

import shutil

from kalibrot_pin.cli import main


def test_datasets_check_of_a_fleet_names_a_campaign_of_another_robot(tmp_path, capsys):
    fleet = tmp_path / "fleet"
    assert main(["fleet", "simulate", str(fleet), "--robots", "2", "--campaigns", "2"]) == 0
    capsys.readouterr()
    assert main(["datasets", "check", str(fleet)]) == 0
    out = capsys.readouterr().out
    assert "fleet: 2 robot(s), 4 campaign(s)" in out and "INVALID" not in out
    robots = sorted(p for p in fleet.iterdir() if p.is_dir())
    first, second = (sorted(p for p in r.iterdir() if p.is_dir()) for r in robots)
    shutil.rmtree(second[-1])
    shutil.copytree(first[-1], second[-1])  # the other robot's files under this robot
    assert main(["datasets", "check", str(fleet)]) == 2
    io = capsys.readouterr()
    bad = [line for line in io.out.splitlines() if line.startswith("INVALID")]
    assert len(bad) == 1 and second[-1].name in bad[0] and "another robot" in bad[0]
    assert "1 of 4 dataset(s) are invalid" in io.err
