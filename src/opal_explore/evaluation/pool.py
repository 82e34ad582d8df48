"""The local backend of a sweep: long-lived worker processes, forks of a fork server that has
imported the stack once, one run at a time each; a run past its time limit is killed and a
worker that died is replaced."""

from __future__ import annotations

import contextlib
import os
import sys
import threading
import time
from collections import deque
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from typing import Any

from opal_explore.config import Config
from opal_explore.errors import OpalInputError
from opal_explore.evaluation.tasks import Runner, RunTask, TaskOutcome, execute, single_thread_env
from opal_explore.world.scene import Scene

# What a worker imports before its first run: the fork server imports it once, and every worker
# (a new one after a crash or a time limit too) starts as a fork of it, in milliseconds instead of
# the second or two a fresh interpreter needs for numpy, numba and scipy.
WORKER_PRELOAD = ("opal_explore.evaluation.run", "opal_explore.evaluation.pool")
REAP_S = 5.0  # a killed worker is waited for this long while the OS reaps it (not tuning: it is already dying)


def _worker_context(runner: Runner):
    """The multiprocessing context for pool workers: a fork server where the platform has one
    (no fork of this process, which may hold threads, scenes and a model client), else spawn.
    A runner defined in a script's ``__main__`` needs spawn, which imports the script in the
    worker (the fork server does not)."""
    import multiprocessing as mp

    if "forkserver" not in mp.get_all_start_methods() or getattr(runner, "__module__", "") == "__main__":
        return mp.get_context("spawn")
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload(list(WORKER_PRELOAD))
    return ctx


def _watch_parent(sweep_pid: int) -> None:
    """End this worker when the sweep process dies (a killed sweep must not leave runs going).
    A worker forked by the fork server is the server's child, and the server ends with the
    sweep, so a change of parent or a vanished sweep process both mean: stop."""
    parent = os.getppid()
    while True:
        if os.getppid() != parent:
            os._exit(1)
        try:
            os.kill(sweep_pid, 0)
        except ProcessLookupError:
            os._exit(1)
        except PermissionError:  # alive, as another user's process: not ours to judge
            pass
        time.sleep(0.5)


def _worker_main(conn, parent_pid: int) -> None:
    """A pool worker: setup (config, runner), scenes, then tasks, until told to stop."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    threading.Thread(target=_watch_parent, args=(parent_pid,), daemon=True).start()
    scenes: dict[str, Scene] = {}
    cfg: Config | None = None
    runner: Runner | None = None
    while True:
        try:
            msg = conn.recv()
        except (EOFError, OSError):
            return
        if msg[0] == "context":  # the sweep's environment, folder and import path of now
            env, folder, path = msg[1], msg[2], msg[3]
            os.environ.clear()
            os.environ.update(env)
            os.chdir(folder)
            sys.path[:] = path
        elif msg[0] == "setup":
            cfg, runner = msg[1], msg[2]
            conn.send(("setup_done",))
        elif msg[0] == "scene":
            scenes[msg[1]] = msg[2]
        elif msg[0] == "task":
            t_task = time.perf_counter()
            task: RunTask = msg[1]
            assert cfg is not None and runner is not None
            outcome = execute(task, scenes[task.scene], cfg, runner, task.out)
            outcome.task_s = time.perf_counter() - t_task
            conn.send(("outcome", outcome))
        else:
            return


@dataclass
class _Worker:
    proc: Any
    conn: Any
    scenes: set[str] = field(default_factory=set)
    task: RunTask | None = None
    deadline: float = float("inf")
    ready: bool = False  # set up (imports done, config and runner received)
    spawned: float = field(default_factory=time.monotonic)


class ProcessPoolBackend:
    """Long-lived worker processes (forks of a fork server), one run at a time each; kills a
    run past its time limit and replaces a worker that died."""

    def __init__(self, workers: int, time_limit_s: float | None = None) -> None:
        if workers < 1:
            raise OpalInputError(f"--workers {workers}: need at least 1")
        self.workers = workers
        self.time_limit_s = time_limit_s
        self.startup_s = 0.0  # summed worker start-up (interpreter, imports, setup)

    def _spawn(self, ctx, cfg: Config, runner: Runner) -> _Worker:
        parent_conn, child_conn = ctx.Pipe(duplex=True)
        saved = {k: os.environ.get(k) for k in single_thread_env()}
        os.environ.update(single_thread_env())
        try:
            proc = ctx.Process(target=_worker_main, args=(child_conn, os.getpid()), daemon=True)
            proc.start()
        finally:
            for k, v in saved.items():
                if v is None:
                    os.environ.pop(k, None)
                else:
                    os.environ[k] = v
        child_conn.close()
        # a forked worker has the fork server's environment, folder and sys.path, which is
        # this process's as it was when the server started: send today's (spawn does the same)
        parent_conn.send(("context", {**os.environ, **single_thread_env()}, os.getcwd(), list(sys.path)))
        parent_conn.send(("setup", cfg, runner))
        return _Worker(proc, parent_conn)

    def run(self, tasks: list[RunTask], scenes: Mapping[str, Scene], cfg: Config,
            runner: Runner) -> Iterator[TaskOutcome]:
        from multiprocessing.connection import wait

        ctx = _worker_context(runner)
        queue = deque(tasks)
        pool: list[_Worker] = []
        try:
            for _ in range(min(self.workers, len(queue))):
                pool.append(self._spawn(ctx, cfg, runner))
            while queue or any(w.task is not None for w in pool):
                for w in pool:
                    if w.task is None and queue:
                        task = queue.popleft()
                        w.task = task
                        with contextlib.suppress(OSError):  # a dead worker shows at its sentinel
                            if task.scene not in w.scenes:
                                w.conn.send(("scene", task.scene, scenes[task.scene]))
                                w.scenes.add(task.scene)
                            w.conn.send(("task", task))
                        w.deadline = (time.monotonic() + self.time_limit_s) if self.time_limit_s else float("inf")
                if not pool:  # every worker died and nothing is queued
                    break
                timeout = max(0.0, min(w.deadline for w in pool) - time.monotonic())
                ready = wait([w.conn for w in pool] + [w.proc.sentinel for w in pool],
                             timeout=None if timeout == float("inf") else timeout)
                for w in list(pool):
                    died = False
                    if w.conn in ready:
                        try:
                            msg = w.conn.recv()
                        except (EOFError, OSError):
                            died = True
                        else:
                            if msg[0] == "setup_done":
                                self.startup_s += time.monotonic() - w.spawned
                                w.ready = True
                            elif msg[0] == "outcome":
                                w.task, w.deadline = None, float("inf")
                                yield msg[1]
                    elif w.proc.sentinel in ready:
                        died = True
                    timed_out = not died and w.task is not None and time.monotonic() >= w.deadline
                    if not (died or timed_out):
                        continue
                    task, w.task = w.task, None
                    self._stop(w)
                    if died and not w.ready:
                        raise RuntimeError(
                            f"a sweep worker could not start (exit code {w.proc.exitcode}): a script that "
                            "runs a sweep must guard it with if __name__ == '__main__'")
                    pool.remove(w)
                    if queue:
                        pool.append(self._spawn(ctx, cfg, runner))
                    if task is None:
                        continue
                    if died:
                        yield TaskOutcome(task, "failed", kind="worker_died",
                                          error=f"the worker process died (exit code {w.proc.exitcode})")
                    else:
                        yield TaskOutcome(task, "failed", kind="time_limit",
                                          error=f"time limit: the run took more than {self.time_limit_s:g} s "
                                                "of wall time")
        finally:
            for w in pool:
                with contextlib.suppress(OSError, ValueError):
                    if w.task is None:
                        w.conn.send(("stop",))
            for w in pool:
                if w.task is not None:
                    self._stop(w)
                else:
                    w.proc.join(2)
                    if w.proc.is_alive():
                        self._stop(w)
                with contextlib.suppress(OSError):
                    w.conn.close()

    @staticmethod
    def _stop(w: _Worker) -> None:
        if w.proc.is_alive():
            w.proc.kill()
        w.proc.join(REAP_S)
