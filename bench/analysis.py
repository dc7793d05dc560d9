"""Log analysis speed and memory, as ratios to references measured in the same run.

Run: ``.venv/bin/python bench/analysis.py [--quick]``. It writes an on-board log of an
hour at 200 Hz (``sim scenario fig15 --duration 3600``: BALANCE_STATE, BALANCE_TRUTH and
BALANCE_SENSORS every tick, 720k rows each) into a temporary folder, then measures:

- re-filtering 1M samples with the replay of the robot's filter step, against filterpy's
  KalmanFilter predict/update (goal >= 500x) and against a C loop of the same step,
  compiled here with the machine's gcc -O2 and called through ctypes (goal: within 3x);
  all three agree to 1e-9 rad;
- loading BALANCE_STATE from the hour's MCAP (goal >= 150k messages/s), against mcap's
  StreamReader walking every record and the indexed reader with json.loads on the
  BALANCE_STATE topic;
- maximum-likelihood tuning of the hour (720k samples; goal <= 10 s);
- `groundstation log refilter HOUR --q-bias ... --out OUT.mcap` end to end as a process
  (goal <= 10 s);
- the peak memory of `log refilter`, `log tune` and `log summary` as processes on a
  one-minute log and on the hour (goal: the hour's peak within 1.2x of the minute's and
  at most 300 MB, so that memory does not grow with the log), and their wall times
  (linear: the hour takes at most 60 times the minute, which is mostly start-up).

``--quick`` uses a 10-minute log and fewer filterpy samples (for a smoke run).

The packages' bytecode is compiled first, as ``make`` installs it: without it each
command compiles the generated dialect in memory (about 30 MB), which raised the
minute's peak and hid as much of the hour's growth.
"""

from __future__ import annotations

import argparse
import compileall
import ctypes
import json
import math
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Final

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
# First, even when PYTHONPATH has it: the script's own folder, which sys.path puts ahead,
# holds this file, whose name would shadow the analysis package.
sys.path.insert(0, str(ROOT))

from analysis.replay import filter_inputs, fold  # noqa: E402
from sim_robot.estimator import kf_noise_si  # noqa: E402

C_SOURCE = r"""
#include <stddef.h>
/* The robot's filter step (sim_robot/estimator.py kf_step) over n samples. */
void refilter(const double *u, const double *z, size_t n, double dt,
              double qa, double qb, double r, double *state, double *out_pitch) {
    double th = state[0], b = state[1], p00 = state[2], p01 = state[3], p11 = state[4];
    for (size_t k = 0; k < n; k++) {
        th = th + dt * (u[k] - b);
        p00 = p00 + dt * (dt * p11 - 2.0 * p01 + qa);
        p01 = p01 - dt * p11;
        p11 = p11 + qb * dt;
        double s = p00 + r, k0 = p00 / s, k1 = p01 / s, y = z[k] - th;
        th = th + k0 * y;
        b = b + k1 * y;
        double n00 = p00 - k0 * p00, n01 = p01 - k0 * p01, n11 = p11 - k1 * p01;
        p00 = n00; p01 = n01; p11 = n11;
        out_pitch[k] = th;
    }
    state[0] = th; state[1] = b; state[2] = p00; state[3] = p01; state[4] = p11;
}
"""


def _best(fn, repeats: int = 3) -> float:
    best = math.inf
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def refilter_speed(n: int, filterpy_n: int) -> dict[str, float]:
    """Samples/s of the replay (the robot's compiled step from boot), filterpy and a C
    loop on the same data."""
    from filterpy.kalman import KalmanFilter

    rng = np.random.default_rng(0)
    u = 0.01 + 0.05 * rng.standard_normal(n)
    z = 0.02 * rng.standard_normal(n)
    dt, qa_p, qb_p, r_p = 0.005, 0.001, 0.004, 0.15
    qa, qb, r = kf_noise_si(qa_p, qb_p, r_p)
    fold(filter_inputs(u[:1000], z[:1000], dt, qa_p, qb_p, r_p, 1.0))  # load the compiled loop
    inputs = filter_inputs(u, z, dt, qa_p, qb_p, r_p, 1.0)
    ours_s = _best(lambda: fold(inputs))
    ours = fold(inputs)["pitch"]

    kf = KalmanFilter(dim_x=2, dim_z=1, dim_u=1)
    kf.F = np.array([[1.0, -dt], [0.0, 1.0]])
    kf.B = np.array([[dt], [0.0]])
    kf.H = np.array([[1.0, 0.0]])
    kf.Q = np.diag([qa, qb]) * dt
    kf.R = np.array([[r]])
    kf.x = np.zeros((2, 1))
    kf.P = np.eye(2) * (math.pi / 180) ** 2
    theirs = np.empty(filterpy_n)
    t0 = time.perf_counter()
    for k in range(filterpy_n):
        kf.predict(u=np.array([[u[k]]]))
        kf.update(np.array([[z[k]]]))
        theirs[k] = kf.x[0, 0]
    fp_s = (time.perf_counter() - t0) * n / filterpy_n

    with tempfile.TemporaryDirectory() as tmp:
        src, lib = Path(tmp) / "kf.c", Path(tmp) / "kf.so"
        src.write_text(C_SOURCE)
        subprocess.run(["gcc", "-O2", "-shared", "-fPIC", "-o", str(lib), str(src)], check=True)
        so = ctypes.CDLL(str(lib))
        dp = ctypes.POINTER(ctypes.c_double)
        so.refilter.argtypes = [
            dp,
            dp,
            ctypes.c_size_t,
            ctypes.c_double,
            ctypes.c_double,
            ctypes.c_double,
            ctypes.c_double,
            dp,
            dp,
        ]
        out = np.empty(n)

        def c_run() -> None:
            state = np.array([0.0, 0.0, (math.pi / 180) ** 2, 0.0, (math.pi / 180) ** 2])
            so.refilter(
                u.ctypes.data_as(dp),
                z.ctypes.data_as(dp),
                n,
                dt,
                qa,
                qb,
                r,
                state.ctypes.data_as(dp),
                out.ctypes.data_as(dp),
            )

        c_s = _best(c_run)
    return {
        "samples": n,
        "ours_samples_per_s": n / ours_s,
        "filterpy_samples_per_s": n / fp_s,
        "c_samples_per_s": n / c_s,
        "vs_filterpy": fp_s / ours_s,
        "c_over_ours": ours_s / c_s,
        "max_diff_filterpy_rad": float(np.max(np.abs(theirs - ours[:filterpy_n]))),
        "max_diff_c_rad": float(np.max(np.abs(out - ours))),
    }


def make_log(folder: Path, seconds: float) -> Path:
    path = folder / f"fig15_{int(seconds)}s.mcap"
    cmd = [
        sys.executable,
        "-m",
        "groundstation.cli",
        "sim",
        "scenario",
        "fig15",
        "--duration",
        str(seconds),
        "--out",
        str(path),
    ]
    subprocess.run(cmd, check=True, capture_output=True, cwd=ROOT)
    return path


def load_speed(path: Path) -> dict[str, float]:
    """BALANCE_STATE messages/s: our loader, mcap's StreamReader, the indexed reader."""
    from mcap.reader import make_reader
    from mcap.stream_reader import StreamReader

    from analysis.load import load_log

    load_log(path, ["BALANCE_STATE"])  # warm: compiled kernels, page cache
    t0 = time.perf_counter()
    log = load_log(path, ["BALANCE_STATE"])
    ours_s = time.perf_counter() - t0
    n = len(log.tables["BALANCE_STATE"])
    t0 = time.perf_counter()
    log_all = load_log(path)
    all_s = time.perf_counter() - t0
    n_all = sum(c.count for c in log_all.channels)
    del log, log_all
    t0 = time.perf_counter()
    records = 0
    with open(path, "rb") as f:
        for _r in StreamReader(f).records:
            records += 1
    stream_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    k = 0
    with open(path, "rb") as f:
        for _s, _c, m in make_reader(f).iter_messages(topics=["/mavlink/BALANCE_STATE"]):
            json.loads(m.data)
            k += 1
    indexed_s = time.perf_counter() - t0
    return {
        "balance_state_messages": n,
        "ours_messages_per_s": n / ours_s,
        "ours_all_channels_messages_per_s": n_all / all_s,
        "streamreader_records_per_s": records / stream_s,
        "streamreader_balance_state_per_s": n / stream_s,
        "indexed_json_loads_per_s": k / indexed_s,
        "vs_streamreader": stream_s / ours_s,
        "vs_indexed_json": indexed_s / ours_s,
    }


def tuning_speed(path: Path) -> dict[str, float]:
    from analysis.load import load_log
    from analysis.refilter import LOG_MESSAGES
    from analysis.tune import tune

    log = load_log(path, LOG_MESSAGES)
    tune(log, "als", with_surface=False)  # warm: the compiled kernels
    t0 = time.perf_counter()
    r = tune(log, "ml", with_surface=False)
    return {
        "samples": r.samples,
        "ml_seconds": time.perf_counter() - t0,
        "likelihood_passes": r.evaluations,
    }


# The child reports its own high-water mark (VmHWM): ru_maxrss would include the pages
# it shared with this process at fork, which has an hour's log loaded by then.
_PEAK = (
    "import atexit, sys\n"
    "hwm = lambda: next(ln.split()[1] for ln in open('/proc/self/status')"
    " if ln.startswith('VmHWM'))\n"
    "atexit.register(lambda: print('PEAK_KIB', hwm(), file=sys.stderr))\n"
    "sys.argv = ['groundstation', *sys.argv[1:]]\n"
    "from groundstation.cli.main import main\n"
    "main()\n"
)


def _peak_run(args: list[str]) -> tuple[float, float]:
    """Wall time (s) and peak resident memory (MB) of one groundstation command."""
    t0 = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-c", _PEAK, *args], capture_output=True, text=True, cwd=ROOT
    )
    wall = time.perf_counter() - t0
    if done.returncode != 0:
        raise SystemExit(done.stderr)
    peak = [ln for ln in done.stderr.splitlines() if ln.startswith("PEAK_KIB")]
    return wall, int(peak[-1].split()[1]) / 1024 if peak else float("nan")


#: The commands whose memory must not grow with the log.
STREAMED: Final = ("refilter", "tune", "summary")


def _command(name: str, path: Path, folder: Path) -> list[str]:
    if name == "refilter":
        out = folder / f"ref_{path.stem}.mcap"
        return ["log", "refilter", str(path), "--q-bias", "0.0003", "--r", "0.2", "--out", str(out)]
    return ["log", name, str(path)]


def end_to_end(path: Path, folder: Path) -> dict[str, float]:
    """`log refilter`, `log tune` and `log summary` as processes: wall time and peak
    resident memory."""
    out = {}
    for name in STREAMED:
        wall, peak = _peak_run(_command(name, path, folder))
        out[f"{name}_seconds"] = wall
        out[f"{name}_peak_mb"] = peak
    return out


SHORT_S: Final = 60.0
GROWTH_GOAL: Final = 1.2
PEAK_GOAL_MB: Final = 300.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    seconds = 600.0 if a.quick else 3600.0
    for package in ("protocol", "sim_robot", "analysis", "groundstation"):
        compileall.compile_dir(ROOT / package, quiet=1)
    print("re-filtering 1M samples (one core)")
    rf = refilter_speed(1_000_000, 5_000 if a.quick else 30_000)
    print(f"  robot's step (numba)  {rf['ours_samples_per_s'] / 1e6:8.1f} M samples/s")
    print(
        f"  filterpy              {rf['filterpy_samples_per_s'] / 1e3:8.1f} k samples/s   ratio "
        f"{rf['vs_filterpy']:8.0f}x  (goal >= 500x)"
    )
    print(
        f"  C -O2 loop            {rf['c_samples_per_s'] / 1e6:8.1f} M samples/s   C is "
        f"{rf['c_over_ours']:.2f}x faster  (goal <= 3x)"
    )
    print(
        f"  agreement: filterpy {rf['max_diff_filterpy_rad']:.1e} rad, C "
        f"{rf['max_diff_c_rad']:.1e} rad"
    )
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        t0 = time.perf_counter()
        path = make_log(folder, seconds)
        print(
            f"on-board log of {seconds:.0f} s at 200 Hz: {path.stat().st_size / 1e6:.0f} MB, "
            f"written in {time.perf_counter() - t0:.0f} s"
        )
        ld = load_speed(path)
        print(f"loading BALANCE_STATE ({ld['balance_state_messages']} messages)")
        print(
            f"  ours                  {ld['ours_messages_per_s'] / 1e3:8.0f} k messages/s  (goal "
            ">= 150k)"
        )
        print(
            f"  ours, every channel   {ld['ours_all_channels_messages_per_s'] / 1e3:8.0f} k "
            "messages/s"
        )
        print(
            f"  mcap StreamReader     {ld['streamreader_records_per_s'] / 1e3:8.0f} k records/s, "
            f"{ld['streamreader_balance_state_per_s'] / 1e3:.0f} k BALANCE_STATE/s undecoded: "
            f"ours {ld['vs_streamreader']:.1f}x"
        )
        print(
            f"  indexed + json.loads  {ld['indexed_json_loads_per_s'] / 1e3:8.0f} k messages/s: "
            f"ours {ld['vs_indexed_json']:.1f}x"
        )
        tu = tuning_speed(path)
        print(
            f"maximum-likelihood tuning of {tu['samples']} samples: {tu['ml_seconds']:.1f} s, "
            f"{tu['likelihood_passes']} likelihoods  (goal <= 10 s)"
        )
        e2e = end_to_end(path, folder)
        short = make_log(folder, SHORT_S)
        e2e_short = end_to_end(short, folder)
        print(
            f"`log refilter` end to end: {e2e['refilter_seconds']:.1f} s (goal <= 10 s), peak "
            f"memory {e2e['refilter_peak_mb']:.0f} MB (goal <= 500 MB)"
        )
        print(
            f"peak memory, {SHORT_S:.0f} s log against the {seconds:.0f} s one (goal: within"
            f" {GROWTH_GOAL}x and <= {PEAK_GOAL_MB:.0f} MB; time linear)"
        )
        failed = []
        for name in STREAMED:
            small, big = e2e_short[f"{name}_peak_mb"], e2e[f"{name}_peak_mb"]
            ratio = big / small
            # Linear or better: the hour takes no more than its length's share of the
            # minute's time (which is mostly the start-up a process pays once).
            growth = e2e[f"{name}_seconds"] / e2e_short[f"{name}_seconds"]
            ok = ratio <= GROWTH_GOAL and big <= PEAK_GOAL_MB
            if not ok:
                failed.append(name)
            print(
                f"  log {name:<9} {small:5.0f} MB -> {big:5.0f} MB  ratio {ratio:4.2f}"
                f"  {'ok' if ok else 'MISSED'};  {e2e_short[f'{name}_seconds']:5.1f} s ->"
                f" {e2e[f'{name}_seconds']:5.1f} s  (x{growth:.1f}; linear:"
                f" <= x{seconds / SHORT_S:.0f})"
            )
        print("memory goals: " + ("met" if not failed else "missed by " + ", ".join(failed)))

if __name__ == "__main__":
    main()
