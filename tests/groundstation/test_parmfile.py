"""Parameter files: round trips of any float32 in both formats (Hypothesis), the other
tools' own layouts read, and bad lines named by number."""

from __future__ import annotations

import struct
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from groundstation.errors import UsageError
from groundstation.parmfile import (
    format_value,
    read_param_file,
    render_param_file,
    write_param_file,
)


def f32(v: float) -> float:
    result: float = struct.unpack("<f", struct.pack("<f", v))[0]
    return result


names = st.from_regex(r"[A-Z][A-Z0-9_]{0,15}", fullmatch=True)
values = st.floats(width=32, allow_nan=False, allow_infinity=False)


@settings(max_examples=60, deadline=None)
@given(params=st.dictionaries(names, values, min_size=1, max_size=30))
def test_any_float32_survives_save_and_load(
    params: dict[str, float], tmp_path_factory: pytest.TempPathFactory
) -> None:
    folder = tmp_path_factory.mktemp("parm")
    for suffix in (".parm", ".params"):
        path = folder / f"robot{suffix}"
        path.write_text(render_param_file(path, params, source="udpout:127.0.0.1:14550"))
        # What a file holds is decimal text; as the float32 it travels as, it is exact.
        back = {p.name: f32(p.value) for p in read_param_file(path)}
        assert back == {k: f32(v) for k, v in params.items()}


@given(values)
def test_format_value_is_the_shortest_exact_text(value: float) -> None:
    text = format_value(value)
    assert f32(float(text)) == f32(value)
    # Significant digits: 300 has one (written out, not 3e+02), 0.015 two.
    digits = len(text.lstrip("-").split("e")[0].replace(".", "").strip("0")) or 1
    if digits > 1:  # one digit fewer would not give the float32 back
        shorter = float(f"{value:.{digits - 1}g}")
        assert abs(shorter) > 3.4028234663852886e38 or f32(shorter) != f32(value)


def test_the_other_tools_layouts_are_read(tmp_path: Path) -> None:
    mavproxy = tmp_path / "mavproxy.parm"
    mavproxy.write_text(
        "# MAVProxy param save\nBAL_K1           110.500000\n"
        "KF_R,0.15  # comma, as Mission Planner\n\n"
    )
    assert [(p.name, p.value, p.line) for p in read_param_file(mavproxy)] == [
        ("BAL_K1", 110.5, 2),
        ("KF_R", 0.15, 3),
    ]
    qgc = tmp_path / "qgc.params"
    qgc.write_text(
        "# Onboard parameters for Vehicle 1\n#\n# Vehicle-Id Component-Id Name Value Type\n"
        "1\t1\tPOS_KP\t60\t9\n1\t1\tPOS_MODE\t1\t6\n"
    )
    assert [(p.name, p.value) for p in read_param_file(qgc)] == [
        ("POS_KP", 60.0),
        ("POS_MODE", 1.0),
    ]


@pytest.mark.parametrize(
    ("text", "line", "needle"),
    [
        ("BAL_K1 1\nKF_R\n", 2, "expected NAME VALUE"),
        ("BAL_K1 one\n", 1, "'one' is not a number"),
        ("# c\n\nBAL_K1 inf\n", 3, "not a finite number"),
        ("A_NAME_LONGER_THAN_16 1\n", 1, "not a parameter name"),
        ("BAL_K1 1\nBAL_K1 2\n", 2, "given twice (line 1 too)"),
        ("1\t1\tKF-R\t1\t9\n", 1, "not a parameter name"),
        # Python's float() reads 1_0 as ten; no parameter file writes it.
        ("BAL_K1 1\nKF_R 1_0\n", 2, "'1_0' is not a number"),
        ("KF_R 0x10\n", 1, "'0x10' is not a number"),
        # QGroundControl's lines: one vehicle a file, a type that holds the value.
        ("1\t1\tPOS_KP\t60\t9\n2\t1\tKF_R\t0.1\t9\n", 2, "vehicle 2, component 1"),
        ("1\t1\tPOS_KP\t60\t9\n1\t190\tKF_R\t0.1\t9\n", 2, "first parameter is for"),
        ("x\t1\tKF_R\t0.1\t9\n", 1, "vehicle id 'x' is not a number"),
        ("1\t1\tKF_R\t0.1\t42\n", 1, "type '42' is not a MAV_PARAM_TYPE"),
        ("1\t1\tKF_R\t0.1\tREAL32\n", 1, "is not a MAV_PARAM_TYPE"),
        ("1\t1\tKF_R\t0.1\t6\n", 1, "0.1 is not what its type 6 holds"),
        ("1\t1\tPOS_MODE\t300\t1\n", 1, "whole numbers 0 to 255"),
    ],
)
def test_a_bad_line_is_named_by_its_number(
    tmp_path: Path, text: str, line: int, needle: str
) -> None:
    path = tmp_path / "bad.parm"
    path.write_text(text)
    with pytest.raises(UsageError) as err:
        read_param_file(path)
    assert str(err.value).startswith(f"{path}:{line}: ") and needle in str(err.value)


def test_format_value_writes_the_digits_out() -> None:
    # `param set LOOP_RATE 300` once printed "LOOP_RATE 3e+02 (was 2e+02)".
    assert [format_value(v) for v in (300.0, 200.0, 110.5, 0.0, -2.5, 1e-5, 1e20)] == [
        "300", "200", "110.5", "0", "-2.5", "1e-05", "1e+20"
    ]  # fmt: skip


def test_a_huge_bad_line_is_named_not_echoed_whole(tmp_path: Path) -> None:
    path = tmp_path / "huge.parm"
    # Under the file's size limit (a 10 MB file is refused whole), a line of 900 KB.
    path.write_text("BAL_K1 1\nKF_R " + "9" * 900_000 + "x\n")
    with pytest.raises(UsageError) as err:
        read_param_file(path)
    message = str(err.value)
    assert message.startswith(f"{path}:2: ") and "is not a number" in message
    assert len(message) < len(str(path)) + 200, len(message)


def test_a_full_disk_fails_the_save_with_status_1_naming_the_file() -> None:
    # `param save` on a full disk: its OSError, which report_errors makes one line naming
    # the file and status 1 (a failure part way, not a usage error).
    with pytest.raises(OSError) as err:
        write_param_file(Path("/dev/full"), {"KF_R": 0.15})
    assert str(err.value.filename) == "/dev/full"
    assert not isinstance(err.value, FileNotFoundError | PermissionError | IsADirectoryError)
