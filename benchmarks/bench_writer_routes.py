"""Where the writing of a reference frame could run: the same work on a writer thread or in a writer process.

A diagnostic for the write-overhead target of issue 22 (docs/datasets.md, "The frame index"): should the
engine's commit move into a process of its own? This renders the 121 reference frames of ``bench_index.py``'s
felt spec here, one after another, and hands each to the same write work (the EXR encoded by OpenEXR into a
temporary file, read back, hashed and fsynced, renamed, its entry's JSON texts made and a journal line appended
and fsynced: the file-system and encoder part of a commit, without the suite's inventory and manifest), done

- ``thread``: on a writer thread of this process (at most two frames waiting), as the engine does;
- ``process``: in one spawned writer process, each frame pickled through a pipe (at most two in flight);
- ``shm``: in one writer process, each frame copied into a shared-memory slot and only its attributes piped.

Each repetition times the frames rendered bare, then each route (their order rotated), then bare again; a
route's overhead is its wall time a frame over the mean of the two bare runs, and its render's own thread CPU
time over theirs (waiting shows on the wall clock only; sharing the machine with the writer shows in the
render's CPU too). ``--work`` replaces the write work with a diagnostic: ``spin`` (2.4 ms of pure Python: the
interpreter lock), ``sleep`` (2.4 ms asleep), ``nosync`` (no fsync), ``raw`` (the raw bytes, no EXR encode).

    .venv/bin/python benchmarks/bench_writer_routes.py                  # 10 repetitions, the real work
    .venv/bin/python benchmarks/bench_writer_routes.py --reps 6 --work spin
    .venv/bin/python benchmarks/bench_writer_routes.py --switch-interval 0.0002

It first prints how much of the interpreter lock OpenEXR's encoder leaves to a thread counting beside it.

Timings on this 2-core machine swing by 2x between runs; compare the routes within one run.
"""

from __future__ import annotations

import argparse
import copy
import hashlib
import json
import multiprocessing as mp
import os
import queue
import shutil
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
sys.path.insert(0, str(REPO / "benchmarks"))

SLOTS = 4  # shared-memory slots (more than the frames in flight)
WORK_S = 0.0024  # the spin and sleep diagnostics: about the real work's CPU time a frame here


def write_work(folder: str, k: int, header: dict, Y: np.ndarray, journal_fd: int, work: str) -> str:
    """The write work of frame ``k`` into ``folder``; returns the file's SHA-256 (empty for spin and sleep)."""
    import OpenEXR

    if work == "spin":
        t = time.perf_counter()
        while time.perf_counter() - t < WORK_S:
            pass
        return ""
    if work == "sleep":
        time.sleep(WORK_S)
        return ""
    name = f"{k:05d}.exr"
    fd, tmp = tempfile.mkstemp(prefix=f".{name}.", suffix=".tmp", dir=folder)
    os.close(fd)
    if work == "raw":
        with open(tmp, "wb") as f:
            f.write(Y.tobytes())
    else:
        with OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage, **header},
                          {"Y": Y}) as f:
            f.write(tmp)
    with open(tmp, "rb") as f:
        data = f.read()
        if work != "nosync":
            os.fsync(f.fileno())
    digest = hashlib.sha256(data).hexdigest()
    os.replace(tmp, os.path.join(folder, name))
    entry = {"path": name, "sha256": digest, "attributes": header}
    json.dumps(entry, indent=1, sort_keys=True)  # the manifest's text of the entry
    os.write(journal_fd, (json.dumps(entry, sort_keys=True, separators=(",", ":")) + "\n").encode())
    if work != "nosync":
        os.fsync(journal_fd)
    return digest


def _open_journal(folder: str) -> int:
    return os.open(os.path.join(folder, "journal"), os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)


def writer_process(conn, folder: str, work: str, shm_name: str | None = None, shape=None) -> None:
    """The writer process: frames from ``conn`` (arrays, or slot numbers into shared memory ``shm_name``)."""
    fd = _open_journal(folder)
    slots = shm = None
    if shm_name:
        from multiprocessing import shared_memory

        shm = shared_memory.SharedMemory(name=shm_name)
        slots = np.ndarray((SLOTS, *shape), dtype=np.float32, buffer=shm.buf)
    try:
        while (msg := conn.recv()) is not None:
            k, header, Y = msg
            conn.send(write_work(folder, k, header, slots[Y] if slots is not None else Y, fd, work))
    finally:
        os.close(fd)
        del slots
        if shm is not None:
            shm.close()
        conn.send("done")


class Bench:
    def __init__(self, work: str, scratch: Path):
        import bench_index as B
        from vtcsuite import fileio as F
        from vtcsuite.render import job as J
        from vtcsuite.scenes.spec import parse_spec

        self.spec = parse_spec(copy.deepcopy(B.SPEC), source="bench_writer_routes").with_overrides(
            {"trajectory.step_mm": 5.0})
        self.n = len(self.spec.distances_mm)
        self.work, self.scratch = work, scratch
        self._render, self._header = J._reference_render, F._header_value
        self.cpu: list = []
        self.ctx = mp.get_context("spawn")

    def render(self, i):
        c = time.thread_time()
        Y, _, attrs = self._render(self.spec, self.spec.textures[0], i)
        self.cpu.append(time.thread_time() - c)
        return np.ascontiguousarray(Y, dtype=np.float32), {k: self._header(v) for k, v in attrs.items()}

    def cpu_mean(self) -> float:
        v = statistics.fmean(self.cpu)
        self.cpu.clear()
        return v

    def bare(self) -> float:
        t = time.perf_counter()
        for i in range(self.n):
            self.render(i)
        return (time.perf_counter() - t) / self.n

    def thread(self) -> float:
        folder = tempfile.mkdtemp(dir=self.scratch)
        fd = _open_journal(folder)
        frames: queue.Queue = queue.Queue(maxsize=2)

        def writer():
            while (item := frames.get()) is not None:
                write_work(folder, *item, fd, self.work)

        th = threading.Thread(target=writer)
        th.start()
        t = time.perf_counter()
        for i in range(self.n):
            Y, h = self.render(i)
            frames.put((i, h, Y))
        frames.put(None)
        th.join()
        dt = (time.perf_counter() - t) / self.n
        os.close(fd)
        return dt

    def process(self, shared: bool = False) -> float:
        from multiprocessing import shared_memory

        folder = tempfile.mkdtemp(dir=self.scratch)
        shape = (self.spec.height_px, self.spec.width_px)
        shm = shared_memory.SharedMemory(create=True, size=SLOTS * int(np.prod(shape)) * 4) if shared else None
        slots = np.ndarray((SLOTS, *shape), dtype=np.float32, buffer=shm.buf) if shared else None
        here, there = self.ctx.Pipe()
        p = self.ctx.Process(target=writer_process, args=(there, folder, self.work, shm.name if shared else None,
                                                          shape), daemon=True)
        p.start()
        try:
            here.send((-1, {}, 0 if shared else np.zeros(shape, np.float32)))  # started: not timed
            here.recv()
            in_flight = 0
            t = time.perf_counter()
            for i in range(self.n):
                Y, h = self.render(i)
                while in_flight >= 2:
                    here.recv()
                    in_flight -= 1
                if shared:
                    slots[i % SLOTS] = Y
                here.send((i, h, i % SLOTS if shared else Y))
                in_flight += 1
                while in_flight and here.poll():
                    here.recv()
                    in_flight -= 1
            here.send(None)
            while here.recv() != "done":
                pass
            return (time.perf_counter() - t) / self.n
        finally:
            p.join(10)
            if p.is_alive():
                p.kill()
                p.join()
            if shm is not None:
                del slots
                shm.close()
                shm.unlink()


def encoder_lock(Y: np.ndarray, header: dict, folder: str, n: int = 200) -> None:
    """Prints how long OpenEXR's encoder holds the interpreter lock a frame: a thread counts in a loop beside
    ``n`` writes of a real frame; at its rate beside sleeps (the lock free), its count says how long it ran, and
    the rest of the wall time it could not run (the lock held by the writes)."""
    import OpenEXR

    def beside(fn):
        count, stop = [0], [False]

        def spin():
            while not stop[0]:
                count[0] += 1

        th = threading.Thread(target=spin)
        th.start()
        time.sleep(0.05)
        c0, t0, cpu0 = count[0], time.perf_counter(), time.thread_time()
        for _ in range(n):
            fn()
        wall, cpu = time.perf_counter() - t0, time.thread_time() - cpu0
        stop[0] = True
        th.join()
        return count[0] - c0, wall, cpu

    path = os.path.join(folder, "lock.exr")
    head = {"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage, **header}

    def write():
        with OpenEXR.File(head, {"Y": Y}) as f:
            f.write(path)

    write()
    counted, wall, cpu = beside(write)
    free, free_wall, _ = beside(lambda: time.sleep(0.001))
    ran_s = counted / (free / free_wall)
    print(f"OpenEXR's encoder: {cpu / n * 1e3:.2f} ms of this thread's CPU a frame; a thread counting beside "
          f"{n} writes could not run for {(wall - ran_s) / n * 1e3:.2f} ms a write (the interpreter lock held)")


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--reps", type=int, default=10, help="repetitions (default 10)")
    ap.add_argument("--work", default="full", choices=["full", "spin", "sleep", "nosync", "raw"],
                    help="the write work (default: full, the real one)")
    ap.add_argument("--switch-interval", type=float, default=None,
                    help="the interpreter's switch interval in seconds for the run (default: Python's, 0.005)")
    args = ap.parse_args(argv)
    if args.switch_interval is not None:
        sys.setswitchinterval(args.switch_interval)
    scratch = Path(tempfile.mkdtemp(prefix="bench_writer_routes."))  # ours: removed after
    try:
        b = Bench(args.work, scratch)
        Y, h = b.render(0)
        b.cpu_mean()
        encoder_lock(Y, h, str(scratch))
        print(f"switch interval {sys.getswitchinterval() * 1e3:g} ms")
        routes = {"thread": b.thread, "process": b.process, "shm": lambda: b.process(shared=True)}
        b.bare()
        for fn in routes.values():  # warm: the texture, the kernels, the first spawn
            fn()
        b.cpu_mean()
        wall = {r: [] for r in routes}
        cpu = {r: [] for r in routes}
        print(f"{b.n} reference frames at 128 px a repetition, work {args.work!r} (ms a frame; overhead over the "
              "bare renders; in brackets the render's own CPU time over theirs)")
        for k in range(args.reps):
            t1, c1 = b.bare(), b.cpu_mean()
            names = list(routes)
            names = names[k % len(names):] + names[:k % len(names)]
            got = {}
            for r in names:
                got[r] = (routes[r](), b.cpu_mean())
            t0 = 0.5 * (t1 + b.bare())
            c0 = 0.5 * (c1 + b.cpu_mean())
            for r, (t, c) in got.items():
                wall[r].append(t / t0 - 1)
                cpu[r].append(c / c0 - 1)
            cells = [f"{r} {t * 1e3:5.2f} {t / t0 - 1:+6.1%} ({c / c0 - 1:+6.1%})" for r, (t, c) in got.items()]
            print(f"{k:3d} bare {t0 * 1e3:5.2f} " + "  ".join(cells), flush=True)
        print("median overhead: " + ", ".join(f"{r} {statistics.median(wall[r]):+.1%} (render CPU "
                                              f"{statistics.median(cpu[r]):+.1%})" for r in routes))
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


if __name__ == "__main__":
    main()
