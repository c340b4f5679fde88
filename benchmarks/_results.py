"""Writing a benchmark's section of benchmarks/RESULTS.md (shared by the scripts here)."""
from __future__ import annotations

import json
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

RESULTS = Path(__file__).resolve().parent / "RESULTS.md"


def record_section(tag: str, title: str, text: str) -> None:
    """Replace what stands between ``<!-- tag:begin -->`` and ``<!-- tag:end -->`` with ``text``;
    a section seen for the first time is appended under the heading ``title``."""
    begin, end = f"<!-- {tag}:begin -->", f"<!-- {tag}:end -->"
    content = RESULTS.read_text() if RESULTS.exists() else "# Benchmark results\n"
    section = f"{begin}\n{text.rstrip()}\n{end}"
    if begin in content:
        before, rest = content.split(begin, 1)
        content = before + section + rest.split(end, 1)[1]
    else:
        content += f"\n## {title}\n\n{section}\n"
    RESULTS.write_text(content)


def run_jobs(fn, jobs: list, n_processes: int) -> list[dict]:
    """``fn`` over ``jobs`` in ``n_processes`` processes, each result printed as one JSON line."""
    rows = []
    with ProcessPoolExecutor(n_processes) as pool:
        for row in pool.map(fn, jobs):
            rows.append(row)
            print(json.dumps(row), flush=True)
    return rows
