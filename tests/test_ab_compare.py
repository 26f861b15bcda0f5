"""`benchmarks/ab_compare.py` takes a git revision's packages apart from the work tree's. Run
from a clean checkout of HEAD against HEAD, the old and the new tracker are the same code: they
must agree bit for bit, and no old module may hold anything of the new packages (the tool's
own check: an import its renaming missed would time the new code as the old, and it then
fails)."""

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
    try:
        out = subprocess.run([sys.executable, str(checkout / "benchmarks" / "ab_compare.py"), "HEAD", "tracker", "single"],
                             capture_output=True, text=True, timeout=300, cwd=checkout)
    finally:
        subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(checkout)], capture_output=True)
    assert out.returncode == 0, out.stderr
    row = json.loads(out.stdout.strip().splitlines()[-1])
    assert row["case"] == "tracker single" and row["identical"] is True
    assert row["old_us_per_scan"] > 0 and row["new_us_per_scan"] > 0
    assert 0.5 < row["new_over_old"] < 2.0  # the same code, timed in turn
