"""Rollout threads of one transition model (``RolloutOptions.workers > 1``).

MuJoCo's ``mj_step`` releases the GIL, so rollouts in threads of one process overlap on the
cores with no pipes and no fork. Each thread owns a simulation context, created once: a copy of
the compiled model (a rollout's settle phase changes the model's timestep), its own MjData, the
sweep's kinematics data and the chunk buffers. A rollout in a thread runs the same code from the
same full reset as in the calling thread, so its result equals the one-at-a-time result bit for bit.

Two uses:
- ``simulate_batch`` runs its rollouts side by side (the calling thread takes its share);
- speculation: the search names the transitions it will likely ask for next, the threads
  simulate them while the search goes on, and the search's own request for one of them takes the
  finished result (or waits for the running one, or runs a not yet started one itself). An unused
  speculative rollout is wasted work on an otherwise idle core, never a different answer: the
  search sees exactly the transitions it would have computed itself.
"""

from __future__ import annotations

import threading
import time
from collections import deque
from collections.abc import Callable, Hashable, Sequence
from typing import TYPE_CHECKING, Any, Protocol

if TYPE_CHECKING:
    from planning.rollout_options import RolloutStats
    from planning.transition import Transition

WAITING, RUNNING, DONE = 0, 1, 2


class Context(Protocol):
    """What the pool writes into a thread's simulation context (planning.simulate.RolloutContext)."""

    task: Task | None
    stats: RolloutStats


class RolloutCancelled(Exception):
    """Raised inside a rollout whose speculative task was cancelled (checked at every chunk)."""


class Task:
    """One unit of thread work: ``fn(context)`` -> Transition; ``key`` names a speculative
    transition (arrangement key, edge) so that the search's request can find it."""

    __slots__ = ("fn", "key", "speculative", "state", "result", "error", "cancelled", "stats", "cpu", "wall")

    def __init__(self, fn: Callable[[Any], Transition], key: Hashable | None = None, speculative: bool = False) -> None:
        # the rollout, called with a thread's context; None once run (its closure holds the transition model)
        self.fn: Callable[[Any], Transition] | None = fn
        self.key, self.speculative = key, speculative
        self.state = WAITING
        self.result: Transition | None = None  # None: cancelled, failed or not run
        self.error: BaseException | None = None
        self.stats: RolloutStats | None = None
        self.cancelled = False
        self.cpu = 0.0  # thread CPU s the task took
        self.wall = 0.0  # wall s from its start to its end


class ThreadPool:
    """Persistent rollout threads, one simulation context each (``contexts``); ``new_stats()`` makes
    the counters a task's rollout writes into (merged by the owner in its own thread: ``finished``)."""

    def __init__(self, contexts: Sequence[Context], new_stats: Callable[[], RolloutStats]) -> None:
        self.cv = threading.Condition()
        self.queue: deque[Task] = deque()
        self.keyed: dict[Hashable, Task] = {}  # key -> speculative task not yet claimed
        self._finished: list[Task] = []  # done tasks whose stats the owner has not merged
        self.closed = False
        self.new_stats = new_stats
        self.threads = [threading.Thread(target=self._loop, args=(c,), daemon=True) for c in contexts]
        for t in self.threads:
            t.start()

    @property
    def size(self) -> int:
        """Number of rollout threads (the calling thread not counted)."""
        return len(self.threads)

    def _loop(self, sim: Context) -> None:
        while True:
            with self.cv:
                while not self.queue and not self.closed:
                    self.cv.wait()
                if self.closed:
                    return
                task = self.queue.popleft()
                task.state = RUNNING
            sim.task, sim.stats = task, self.new_stats()
            c, t = time.thread_time(), time.perf_counter()
            try:
                task.result = _run(task, sim)
            except RolloutCancelled:
                task.result = None
            except BaseException as e:  # handed to the thread that claims the task
                task.error = e
            task.cpu, task.wall = time.thread_time() - c, time.perf_counter() - t
            task.stats, sim.task = sim.stats, None
            task.fn = None  # the closure holds the transition model: a finished task must not keep it alive
            with self.cv:
                task.state = DONE
                self._finished.append(task)
                if task.key is not None and task.result is None and self.keyed.get(task.key) is task:
                    del self.keyed[task.key]  # cancelled or failed: the owner computes it itself
                self.cv.notify_all()

    def submit(self, task: Task, front: bool = False) -> None:
        """Queue a task (``front``: before the waiting speculative ones)."""
        with self.cv:
            if front:
                self.queue.appendleft(task)
            else:
                self.queue.append(task)
            if task.key is not None:
                self.keyed[task.key] = task
            self.cv.notify()

    def holds(self, key: Hashable) -> bool:
        """True if a speculative task for ``key`` is waiting, running or done and not yet claimed."""
        return key in self.keyed

    def claim(self, task: Task) -> bool:
        """False if ``task`` had not started (it is withdrawn: the caller runs it itself); else wait
        until it is done and return True (its result, error or cancellation is then on the task)."""
        with self.cv:
            if task.state == WAITING:
                self.queue.remove(task)
                if task.key is not None and self.keyed.get(task.key) is task:
                    del self.keyed[task.key]
                return False
            while task.state != DONE:
                self.cv.wait()
            if task.key is not None and self.keyed.get(task.key) is task:
                del self.keyed[task.key]
        if task.error is not None:
            raise task.error
        return True

    def steal(self, tasks: list[Task]) -> Task | None:
        """The last of ``tasks`` that has not started, withdrawn for the caller to run (None if every one
        has started): the caller works from the back while the threads take from the front."""
        with self.cv:
            for task in reversed(tasks):
                if task.state == WAITING:
                    self.queue.remove(task)
                    if task.key is not None and self.keyed.get(task.key) is task:
                        del self.keyed[task.key]
                    task.state = DONE
                    return task
        return None

    def run_waiting_speculation(self, sim: Context) -> bool:
        """Run the first waiting speculative task in the caller's context ``sim`` (it stays claimable
        by its key); False if none waits. What a caller does while it waits for a running task."""
        with self.cv:
            task = next((t for t in self.queue if t.speculative), None)
            if task is None:
                return False
            self.queue.remove(task)
            task.state = RUNNING
        try:
            task.result = _run(task, sim)
        except BaseException as e:
            task.error = e
        task.fn = None
        with self.cv:
            task.state = DONE
            self.cv.notify_all()
        return True

    def take(self, key: Hashable) -> Task | None:
        """The speculative task for ``key``, done (waited for if running); None if there is none or it
        had not started (withdrawn) or was cancelled: the caller then computes the transition itself."""
        task = self.keyed.get(key)
        if task is None or not self.claim(task) or task.result is None:
            return None
        return task

    def withdraw_speculation(self) -> None:
        """Drop the speculative tasks that have not started (running and finished ones stay)."""
        with self.cv:
            keep = deque(t for t in self.queue if not t.speculative)
            for t in self.queue:
                if t.speculative and t.key is not None:
                    self.keyed.pop(t.key, None)
                    t.fn = None
            self.queue = keep

    def speculative_in_flight(self) -> int:
        """Speculative tasks waiting or running."""
        with self.cv:
            return sum(1 for t in self.keyed.values() if t.state != DONE)

    def cancel_speculation(self) -> None:
        """Drop the waiting speculative tasks and stop the running ones at their next chunk check."""
        self.withdraw_speculation()
        with self.cv:
            for t in self.keyed.values():
                if t.state == RUNNING:
                    t.cancelled = True

    def finished(self) -> list[Task]:
        """The tasks done since the last call (their counters are the owner's to merge)."""
        with self.cv:
            out, self._finished = self._finished, []
        return out

    def close(self) -> None:
        """Stop the threads (a running rollout is cancelled at its next chunk check)."""
        with self.cv:
            self.closed = True
            self.queue.clear()
            for t in self.keyed.values():
                t.cancelled = True
            self.cv.notify_all()
        for thread in self.threads:
            if thread is not threading.current_thread():
                thread.join(timeout=5.0)
        self.threads = []


def _run(task: Task, sim: Context) -> Transition:
    """``task.fn(sim)``; a task runs once (its function is dropped afterwards)."""
    if task.fn is None:
        raise RuntimeError("a rollout task ran twice")
    return task.fn(sim)
