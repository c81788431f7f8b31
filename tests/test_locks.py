"""The caches that sweep workers share make an entry once: two processes racing for the same demo dataset or
feature-cache entry (spawned, started together at a barrier) -> exactly one makes it, both get the same result.

The feature-cache race runs by default (~10 s: two interpreters importing torch); the demo race is ``heavy``.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from pathlib import Path

import numpy as np
import pytest

from rclip_policy.common.locks import entry_lock, lock_path
from rclip_policy.data.episodes import Episode

from fakes import FakeEncoder

SPAWN = mp.get_context("spawn")  # a fresh interpreter per worker, as a Ray worker is


class SlowEncoder(FakeEncoder):
    """A fake encoder that takes its time and notes (in ``count_file``) each process that encodes with it."""

    def __init__(self, count_file: Path) -> None:
        super().__init__()
        self.count_file = count_file

    def encode_image(self, rgb, mask=None):
        if self.image_calls == 0:  # once per process that encodes
            with open(self.count_file, "a") as fh:
                fh.write(f"{os.getpid()}\n")
        time.sleep(0.5)  # long enough that the other process arrives while this one holds the lock
        return super().encode_image(rgb, mask)


def _episodes() -> list[Episode]:
    rng = np.random.default_rng(0)
    return [Episode("switch_on_light", "switch on light", s, rgb=rng.integers(0, 256, (4, 16, 16, 3), np.uint8),
                    mask=rng.integers(0, 2, (4, 16, 16), np.uint8), proprio=rng.normal(size=(4, 9)).astype(np.float32),
                    actions=rng.normal(size=(3, 9)).astype(np.float32), rewards=np.zeros(3, np.float32),
                    success=np.array([False, False, True])) for s in range(2)]


def _encode_worker(barrier, cache_dir: Path, count_file: Path, result_file: Path) -> None:
    import torch

    from rclip_policy.rollouts.feature_cache import cached_features

    torch.set_num_threads(1)
    barrier.wait()
    res = cached_features(SlowEncoder(count_file), _episodes, cache_dir, "dataset-a", image_size=16)
    np.savez(result_file, hit=res.hit, image=np.concatenate([f.image for f in res.features]),
             text=np.concatenate([f.text for f in res.features]))


def _collect_worker(barrier, data_dir: Path, count_file: Path, result_file: Path) -> None:
    from rclip_policy.data import demos

    stage = demos._stage

    def counted(cfg, staging, progress):  # counts the processes that actually collect
        with open(count_file, "a") as fh:
            fh.write(f"{os.getpid()}\n")
        return stage(cfg, staging, progress)

    demos._stage = counted
    barrier.wait()
    path = demos.collect_demos(demos.DemoConfig("switch_on_light", episodes=1, image_size=16), data_dir,
                               progress=False)
    result_file.write_text(str(path))


def _race(target, tmp_path: Path, shared: Path) -> list[Path]:
    """Run ``target`` in two spawned processes released together; returns their result files."""
    barrier = SPAWN.Barrier(2)
    results = [tmp_path / f"result{i}.npz" for i in range(2)]
    procs = [SPAWN.Process(target=target, args=(barrier, shared, tmp_path / "count.txt", r)) for r in results]
    for p in procs:
        p.start()
    for p in procs:
        p.join(timeout=240)
    assert [p.exitcode for p in procs] == [0, 0]
    return results


def test_two_processes_racing_for_a_feature_cache_entry_encode_once(tmp_path: Path) -> None:
    a, b = (np.load(r) for r in _race(_encode_worker, tmp_path, tmp_path / "cache"))
    assert len((tmp_path / "count.txt").read_text().split()) == 1  # exactly one process encoded
    assert sorted([bool(a["hit"]), bool(b["hit"])]) == [False, True]  # the other read its file
    np.testing.assert_array_equal(a["image"], b["image"])
    np.testing.assert_array_equal(a["text"], b["text"])
    (entry,) = (tmp_path / "cache").glob("*.npz")
    assert lock_path(entry).exists() and lock_path(entry).parent == entry.parent  # the lock beside the entry


@pytest.mark.heavy  # two fresh interpreters import MuJoCo and render a demo: ~20 s on the 2 shared cores
@pytest.mark.timeout(600)
def test_two_processes_racing_for_a_demo_dataset_collect_once(tmp_path: Path) -> None:
    from rclip_policy.data.demos import load_demos

    results = _race(_collect_worker, tmp_path, tmp_path / "demos")
    assert len((tmp_path / "count.txt").read_text().split()) == 1  # exactly one process collected
    paths = {r.read_text() for r in results}
    assert len(paths) == 1
    (episode,) = load_demos(paths.pop())
    assert episode.task == "switch_on_light" and episode.succeeded


def test_entry_lock_excludes_a_second_holder(tmp_path: Path) -> None:
    from filelock import FileLock, Timeout

    entry = tmp_path / "sub" / "entry.npz"
    with entry_lock(entry):
        assert lock_path(entry) == tmp_path / "sub" / ".entry.npz.lock"
        with pytest.raises(Timeout):
            FileLock(lock_path(entry)).acquire(timeout=0.1)  # another holder (as another process) must wait
    FileLock(lock_path(entry)).acquire(timeout=0.1)  # released on exit
