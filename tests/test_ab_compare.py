"""`benchmarks/ab_compare.py` takes a git revision's packages apart from the work tree's. Run
from a clean checkout of HEAD against HEAD, the old and the new tracker are the same code: they
must agree bit for bit, and no old module may hold anything of the new packages (the tool's
own check: an import its renaming missed would time the new code as the old, and it then
fails). The tracker and the fleet benchmark are run that way."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ab_compare_of_head_against_a_clean_checkout_of_head_is_identical(tmp_path):
    checkout = tmp_path / "head"
    subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", str(checkout), "HEAD"],
                   check=True, capture_output=True)
    tool = str(checkout / "benchmarks" / "ab_compare.py")
    try:
        outs = [subprocess.run([sys.executable, tool, "HEAD", *what], capture_output=True, text=True, timeout=300,
                               cwd=checkout)
                for what in (["tracker", "single"], ["fleet", "--boats", "30", "--sim-s", "2"])]
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(checkout)], capture_output=True)
    rows = []
    for out in outs:
        assert out.returncode == 0, out.stderr
        rows.append(json.loads(out.stdout.strip().splitlines()[-1]))
    tracker, fleet = rows
    assert tracker["case"] == "tracker single" and tracker["identical"] is True
    assert tracker["old_us_per_scan"] > 0 and tracker["new_us_per_scan"] > 0
    assert fleet["case"] == "fleet 30 boats 2 s" and fleet["identical"] is True
    assert fleet["old_s"] > 0 and fleet["new_s"] > 0
    for row in rows:
        assert 0.5 < row["new_over_old"] < 2.0  # the same code, timed in turn
