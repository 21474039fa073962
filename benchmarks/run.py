"""Run the benchmarks and record their ratios in benchmarks/RESULTS.md.

Each ``benchmarks/bench_<name>.py`` defines ``main() -> str``: it times recepfl against a
baseline run in the same process and returns a Markdown section (ratios, never bare times as
the verdict). ``python benchmarks/run.py [name ...]`` runs all or some; the sections of the
benchmarks not run are kept from the existing RESULTS.md.
"""

from __future__ import annotations

import datetime
import importlib.util
import os
import platform
import re
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "RESULTS.md"
MARK = re.compile(r"<!-- bench:(\w+) -->\n(.*?)<!-- /bench:\1 -->\n", re.S)


def _load(name: str):
    spec = importlib.util.spec_from_file_location(f"bench_{name}", HERE / f"bench_{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _cpu() -> str:
    """The CPU's model name and the cores this process may use (the figures depend on both)."""
    model = platform.processor() or "CPU"
    try:
        with open("/proc/cpuinfo") as f:
            model = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), model)
    except OSError:
        pass
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return f"{model}, {cores} cores"


def main(argv: list[str]) -> int:
    available = sorted(p.stem[len("bench_"):] for p in HERE.glob("bench_*.py"))
    chosen = argv or available
    unknown = [n for n in chosen if n not in available]
    if unknown:
        print(f"error: no benchmark named {', '.join(unknown)}; have {', '.join(available)}", file=sys.stderr)
        return 2
    sections = dict(MARK.findall(RESULTS.read_text())) if RESULTS.exists() else {}
    for name in chosen:
        print(f"== benchmark {name}", file=sys.stderr)
        text = _load(name).main().rstrip() + "\n"
        stamp = datetime.date.today().isoformat()
        sections[name] = f"{text}\n_run {stamp} on {platform.machine()} ({_cpu()}), {platform.python_version()}_\n"
        print(text)
    body = ["# Benchmark results", "",
            "Ratios against a baseline timed in the same process (machines here are small and noisy:",
            "bare times are context, the ratio is the result). Regenerate with `make bench`.", ""]
    for name in sorted(sections):
        body.append(f"<!-- bench:{name} -->\n{sections[name].rstrip()}\n<!-- /bench:{name} -->\n")
    RESULTS.write_text("\n".join(body))
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
