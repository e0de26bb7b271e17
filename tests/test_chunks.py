"""The recorder's chunk file on its own: the sync period (its unsynced window) is a parameter."""

from __future__ import annotations


import pytest
from waits import wait_until

from fleet.chunks import SYNC_PERIOD, ChunkWriter, read_chunks


def test_the_sync_period_sets_how_long_appended_records_stay_unsynced(tmp_path):
    assert SYNC_PERIOD == 0.1
    fast = ChunkWriter(tmp_path / "fast.chunks", sync_period=0.02)
    slow = ChunkWriter(tmp_path / "slow.chunks", sync_period=3600.0)  # no wake-up within the test, however slow
    try:
        for k in range(10):
            fast.append(bytes([k]) * 8)
            slow.append(bytes([k]) * 8)
        wait_until(lambda: len(read_chunks(tmp_path / "fast.chunks")[0]) >= 10, 10.0,
                   "the fast writer's next wake-up (0.02 s) syncing its 10 records", 0.01)
        assert len(read_chunks(tmp_path / "fast.chunks")[0]) == 10
        assert read_chunks(tmp_path / "slow.chunks") == ([], 0)  # still in the unsynced window
    finally:
        fast.close()
        slow.close()
    assert len(read_chunks(tmp_path / "slow.chunks")[0]) == 10  # close() writes the rest
    assert not (tmp_path / "slow.chunks.reserve").exists()
    with pytest.raises(ValueError, match="sync period"):
        ChunkWriter(tmp_path / "bad.chunks", sync_period=float("nan"))
