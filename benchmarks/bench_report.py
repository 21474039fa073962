"""`make report` from a fresh clone: the venv, every stage, the report, then the no-op rerun.

Clones the repository's HEAD into a temporary folder (what a user or CI gets: no venv, no
numba cache, no build/), runs ``make venv`` and ``make report`` there and reads the stage times
that ``make report`` prints (pipelines/report.mk: "make report: STAGE took X s"). The CPU column
is the children's user + system time (``resource.RUSAGE_CHILDREN``), so the wall time can be set
against what two cores could do at best (CPU / 2). Then ``make -q report/index.html`` must say
up to date and a second ``make report`` must run no stage. Issue 12's bar: ≤ 45 s at low load.
"""

from __future__ import annotations

import os
import re
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

from timing import load  # noqa: E402

GOAL = 45.0
STAGE = re.compile(r"^make report: (.+?) took ([0-9.]+) s$", re.M)


def _children_cpu() -> float:
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def _timed(args: list[str], cwd: Path) -> tuple[float, float, str]:
    """(wall s, CPU s of the children, stdout) of one command; a failure stops the benchmark."""
    cpu0, t0 = _children_cpu(), time.perf_counter()
    done = subprocess.run(args, cwd=cwd, capture_output=True, text=True)
    wall, cpu = time.perf_counter() - t0, _children_cpu() - cpu0
    if done.returncode != 0:
        raise SystemExit(f"error: {' '.join(args)} failed in the fresh clone ({done.returncode}):\n"
                         + done.stderr[-2000:])
    return wall, cpu, done.stdout


def main() -> str:
    repo = HERE.parent
    before = os.getloadavg()
    with tempfile.TemporaryDirectory(prefix="recepfl-fresh-") as tmp:
        clone = Path(tmp) / "recepfl"
        subprocess.run(["git", "clone", "-q", str(repo), str(clone)], check=True)
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=clone,
                              capture_output=True, text=True, check=True).stdout.strip()
        load_venv = load()
        venv_wall, venv_cpu, _ = _timed(["make", "venv"], clone)
        load_report = load()
        report_wall, report_cpu, out = _timed(["make", "report"], clone)
        stages = [(name, float(took)) for name, took in STAGE.findall(out)]
        noop = subprocess.run(["make", "-q", "report/index.html"], cwd=clone).returncode == 0
        rerun_wall, _, rerun_out = _timed(["make", "report"], clone)
        rerun_stages = [name for name, _ in STAGE.findall(rerun_out) if not name.startswith("everything")]
    after = os.getloadavg()
    total = venv_wall + report_wall
    verdict = "met" if total <= GOAL else "not met"
    lines = [
        "## make report from a fresh clone (aim: ≤ 45 s at low load, the second run a no-op)",
        "",
        f"`git clone` of HEAD ({head}) into a temporary folder, then `make venv` and `make report` there"
        " (no venv, no numba cache, no build/ beforehand); stage times as make report prints them"
        " (stages run two at a time, so they overlap). CPU: the children's user + system time;"
        " CPU / 2 is what two fully used cores would take.",
        "",
        "| step | wall s | CPU s | load (1 min) |",
        "| --- | --- | --- | --- |",
        f"| make venv (uv where it can be had, else pip; from the machine's wheels) | {venv_wall:.1f} | {venv_cpu:.1f} | {load_venv:.1f} |",
        f"| make report (every stage) | {report_wall:.1f} | {report_cpu:.1f} (/ 2 = {report_cpu / 2:.1f}) | {load_report:.1f} |",
        f"| **fresh clone to report/index.html** | **{total:.1f}** ({verdict}) | {venv_cpu + report_cpu:.1f} | |",
        f"| second make report | {rerun_wall:.1f} | | {after[0]:.1f} |",
        "",
        "| stage | wall s |",
        "| --- | --- |",
    ]
    lines += [f"| {name} | {took:.1f} |" for name, took in stages]
    lines += [
        "",
        f"Second run: `make -q report/index.html` {'up to date' if noop else 'NOT up to date'};"
        f" stages run again: {', '.join(rerun_stages) if rerun_stages else 'none'}."
        f" Load average (1/5/15 min) before {before[0]:.1f}/{before[1]:.1f}/{before[2]:.1f},"
        f" after {after[0]:.1f}/{after[1]:.1f}/{after[2]:.1f} on {os.cpu_count()} cores.",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    print(main())
