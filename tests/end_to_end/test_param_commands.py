"""`groundstation param ...` against `sim serve`: the robot's own values are the check
(read by the test's observer through the protocol client), files round-trip in both
tools' formats, and a bad file changes nothing."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from protocol.robot.params import CONTRACT_SPECS
from protocol.services import float32

Fixture = Callable[..., Any]


def test_save_set_diff_load_round_trip_in_both_formats(
    robot: Fixture, gs: Fixture, observe: Fixture, tmp_path: Path
) -> None:
    r = robot()
    obs = observe(r.url)
    before = obs.conn.param_list()
    parm, params = tmp_path / "robot.parm", tmp_path / "robot.params"
    assert f"saved {len(before)} parameters" in gs(r.url, "param", "save", str(parm)).ok()
    gs(r.url, "param", "save", str(params)).ok()
    assert "KF_Q_ANGLE       0.001" in parm.read_text()
    assert "1\t1\tKF_Q_ANGLE\t0.001\t9" in params.read_text()

    out = gs(r.url, "param", "set", "BAL_K1", "100.25").ok()
    assert out.strip() == "BAL_K1 100.25 (was 110.5)"
    gs(r.url, "param", "set", "KF_R", "0.3").ok()
    assert obs.conn.param_get("BAL_K1") == 100.25

    diff = gs(r.url, "param", "diff", str(params)).ok().splitlines()
    assert [d.split() for d in diff[:-1]] == [
        ["BAL_K1", "100.25", "110.5"],
        ["KF_R", "0.3", "0.15"],
    ]
    assert diff[-1].startswith("2 differences")

    dry = gs(r.url, "param", "load", str(parm), "--dry-run").ok()
    assert "would set BAL_K1 100.25 -> 110.5" in dry and "nothing sent" in dry
    assert obs.conn.param_get("BAL_K1") == 100.25

    loaded = gs(r.url, "param", "load", str(parm)).ok()
    assert f"2 changed, {len(before) - 2} already equal" in loaded
    assert obs.conn.param_list() == before
    assert (
        gs(r.url, "param", "diff", str(parm)).ok().strip()
        == f"0 differences between the robot and {parm}"
    )


def test_list_shows_the_declaration_and_get_reads_the_robot(robot: Fixture, gs: Fixture) -> None:
    r = robot("--set", "POS_KP=55")
    lines = gs(r.url, "param", "list", "pos_*").ok().splitlines()
    specs = {s.name: s for s in CONTRACT_SPECS}
    rows = {ln.split()[0]: ln for ln in lines[1:]}
    assert set(rows) == {n for n in specs if n.startswith("POS_")}
    assert rows["POS_KP"].split()[1] == "55*"  # differs from the default
    assert specs["POS_KD"].description in rows["POS_KD"] and "deg.s/m" in rows["POS_KD"]
    table = json.loads(gs(r.url, "param", "list", "KF_R", "--json").ok())
    assert table == [
        {
            "name": "KF_R",
            "value": pytest.approx(float32(0.15)),
            "default": 0.15,
            "unit": "deg^2",
            "min": specs["KF_R"].minimum,
            "max": specs["KF_R"].maximum,
            "description": specs["KF_R"].description,
        }
    ]
    assert gs(r.url, "param", "get", "pos_kp").ok().strip() == "POS_KP 55"


def test_a_bad_file_or_value_changes_nothing(
    robot: Fixture, gs: Fixture, observe: Fixture, tmp_path: Path
) -> None:
    r = robot()
    obs = observe(r.url)
    before = obs.conn.param_list()

    bad_line = tmp_path / "bad.parm"
    bad_line.write_text("# tuned\nBAL_K1 100\nKF_R\n")
    ran = gs(r.url, "param", "load", str(bad_line))
    assert ran.code == 2 and f"{bad_line}:3:" in ran.one_error()

    not_a_number = tmp_path / "nan.parm"
    not_a_number.write_text("BAL_K1 100\nKF_R abc\n")
    ran = gs(r.url, "param", "load", str(not_a_number))
    assert ran.code == 2 and ":2:" in ran.one_error() and "not a number" in ran.err

    out_of_range = tmp_path / "range.params"
    out_of_range.write_text("1\t1\tBAL_K1\t100\t9\n1\t1\tKF_R\t-1\t9\n1\t1\tNOPE\t1\t9\n")
    ran = gs(r.url, "param", "load", str(out_of_range))
    line = ran.one_error()
    assert ran.code == 1 and ":2: KF_R: -1 is outside the range" in line
    assert "(and 1 more)" in line and "nothing was sent" in line

    for args, code, needle in [
        (["set", "KF_R", "-1"], 1, "outside the range"),
        (["set", "NOPE_X", "1"], 1, "unknown parameter 'NOPE_X'"),
        (["set", "KF_R", "abc"], 2, "valid number"),
        (["get", "NOPE_X"], 1, "unknown parameter"),
        (["load", str(tmp_path / "missing.parm")], 2, "no such file"),
    ]:
        ran = gs(r.url, "param", *args)
        assert ran.code == code and needle in ran.one_error(), (args, ran.err)
    # Not one of those reached the robot's table.
    assert obs.conn.param_list() == before
