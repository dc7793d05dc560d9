"""``python -m interop [--out DIR] [--only NAME...]``: every interop check, then a table.

Exit 0 when nothing failed (a check whose tool or command is missing is SKIP, with the
reason), 1 otherwise.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import time
import traceback
from collections.abc import Callable
from pathlib import Path

from interop.common import ROOT, TOOLS_PY, Outcome, private_env
from interop.docs_example_check import check_docs_example
from interop.mavproxy_check import check_mavproxy
from interop.mavproxy_log_check import check_mavproxy_logs
from interop.mavproxy_wp_check import check_mavproxy_wp
from interop.mavsdk_check import check_mavsdk
from interop.mavsdk_log_check import check_mavsdk_logs
from interop.mavsdk_mission_check import check_mavsdk_mission
from interop.mcap_check import check_node, check_rerun, write_files
from interop.tlog_check import check_tlog


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m interop", description=__doc__)
    ap.add_argument("--out", type=Path, default=ROOT / "out" / "interop")
    ap.add_argument(
        "--only", nargs="*", default=None, help="mavproxy mavsdk tlog mcap (default: all)"
    )
    args = ap.parse_args(argv)
    work: Path = args.out.resolve()
    if work.exists():
        shutil.rmtree(work)
    work.mkdir(parents=True)
    if not TOOLS_PY.exists():
        print(
            f"interop: no tool environment at {TOOLS_PY.parent.parent}: run make interop",
            file=sys.stderr,
        )
        return 2
    env = private_env(work)
    wanted = set(args.only) if args.only else {"mavproxy", "mavsdk", "tlog", "mcap"}
    results: list[Outcome] = []
    tlog: Path | None = None

    def run(name: str, fn: Callable[[], Outcome | list[Outcome]]) -> None:
        if name not in wanted:
            return
        start = time.monotonic()
        print(f"interop: {name} ...", flush=True)
        try:
            got = fn()
        except Exception as exc:  # one broken check must not hide the others' results
            traceback.print_exc()
            got = Outcome(name, "FAIL", problems=[f"{type(exc).__name__}: {exc}"])
        for o in got if isinstance(got, list) else [got]:
            o.figures.append(f"{time.monotonic() - start:.0f} s")
            results.append(o)

    def mavproxy() -> Outcome:
        nonlocal tlog
        outcome, tlog = check_mavproxy(work, env)
        return outcome

    run("mavproxy", mavproxy)
    run("mavproxy", lambda: check_mavproxy_wp(work, env))
    run("mavproxy", lambda: check_mavproxy_logs(work, env))
    run("mavsdk", lambda: check_mavsdk(work, env))
    run("mavsdk", lambda: check_mavsdk_logs(work, env))
    run("mavsdk", lambda: check_docs_example(work, env))
    run("mavsdk", lambda: check_mavsdk_mission(work, env))
    run("tlog", lambda: check_tlog(work, env, tlog))

    def mcap() -> list[Outcome]:
        files = write_files(work, env)
        return [check_node(files, env), check_rerun(files, env)]

    run("mcap", mcap)
    print_table(results)
    print(f"interop: files in {work}")
    return 1 if any(o.status == "FAIL" for o in results) else 0


def print_table(results: list[Outcome]) -> None:
    width = max([len(o.name) for o in results] + [5])
    print()
    print(f"{'check':<{width}}  result  figures")
    print(f"{'-' * width}  ------  -------")
    for o in results:
        print(f"{o.name:<{width}}  {o.status:<6}  {'; '.join(o.figures)}")
        for p in o.problems:
            print(f"{'':<{width}}          {'why' if o.status == 'SKIP' else 'FAIL'}: {p}")


if __name__ == "__main__":
    sys.exit(main())
