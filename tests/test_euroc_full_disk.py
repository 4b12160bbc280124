"""A EuRoC folder read with its frame cache on a full disk: the frames come from the files
(one warning), not a harness error; on the real micro sequence in ../shared."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from tests.test_ownership_cache import _on_tiny_disk

EUROC = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "euroc_v1_01_micro"


@pytest.mark.slow
def test_a_euroc_run_with_its_cache_on_a_full_disk_reads_the_files():
    if not (EUROC / "mav0").is_dir():
        pytest.skip(f"the real EuRoC sequence is not here ({EUROC.name} in ../shared/data)")
    proc = _on_tiny_disk("3m", sys.executable, "-m", "vio_gym.cli", "run", "gt_replay", f"euroc:{EUROC}",
                         "--duration", "1.0")
    # before: put_parts raised ENOSPC from inside the run (outcome error, exit 2)
    assert proc.returncode == 0, (proc.returncode, proc.stderr[-2000:])
    assert "outcome    ok" in proc.stdout and "full disk" in proc.stderr
