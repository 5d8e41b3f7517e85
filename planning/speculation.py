"""The rollout threads of one transition model and its speculation (docs/design.md, "Parallel rollouts").

:class:`RolloutThreads` owns the thread pool of planning/batch.py (started on first use, one
:class:`~planning.simulate.RolloutContext` per thread), merges the counters of finished thread
tasks into the model's (in the calling thread, so without races), runs a batch of rollouts side by
side, and keeps speculation to what pays: a speculative rollout pays only while a rollout thread
runs beside the caller's, so when the threads get less than ``SPECULATION_MIN_SHARE`` of a core
(measured per speculative rollout, thread CPU / wall: other processes hold the cores) speculation
pauses, probing every ``SPECULATION_PROBE_EVERY``-th request (see
docs/transition.md#planning-time-with-rollout-threads).

Which transitions to speculate on is the transition model's choice (``MujocoTransitionModel.speculate``:
the caller's guesses that need physics); the search that names them asks for exactly what it would
alone, so speculation never changes an answer, only who computes it.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable, Sequence

from planning.batch import RUNNING, Task, ThreadPool
from planning.rollout_options import RolloutError, RolloutStats
from planning.simulate import RolloutContext
from planning.transition import Transition

SPECULATION_MIN_SHARE = 0.7
SPECULATION_PROBE_EVERY = 16
_CORE_SHARE = [1.0]  # running estimate of that share in this process (the machine's, not one model's)

Job = Callable[[RolloutContext], Transition]  # a rollout, run in whichever context gets it


class RolloutThreads:
    """The ``size`` rollout threads beside the caller's (``new_context()`` makes each one's context)."""

    def __init__(self, size: int, new_context: Callable[[], RolloutContext]) -> None:
        self.size = size
        self._new_context = new_context
        self.pool: ThreadPool | None = None  # started on first use
        self._calls = 0  # speculation requests (the busy-cores probe counts them)

    def started(self) -> ThreadPool:
        """The pool, started now if it was not."""
        if self.pool is None:
            self.pool = ThreadPool([self._new_context() for _ in range(self.size)], RolloutStats)
        return self.pool

    def merge_finished(self, stats: RolloutStats) -> None:
        """Add the counters of finished thread tasks to ``stats`` and update the core-share estimate."""
        if self.pool is None:
            return
        for task in self.pool.finished():
            if task.stats is not None:
                stats.add(task.stats)
            if task.speculative and task.result is None and task.error is None:
                stats.speculative_cancelled += 1
            elif task.speculative:
                stats.speculative += 1
            if task.speculative and task.wall > 0.005:
                # the share of a core the thread got (see docs/measurements.md#speculation)
                _CORE_SHARE[0] = 0.7 * _CORE_SHARE[0] + 0.3 * min(task.cpu / task.wall, 1.0)

    def speculated(self, key: Hashable, caller: RolloutContext, stats: RolloutStats) -> Transition | None:
        """The result of the speculative rollout of ``key`` for a request (None if there is none, or it had
        not started: the caller then simulates it itself). While a thread still runs it, the caller
        simulates the next waiting guesses in its own context ``caller``."""
        if self.pool is None:
            return None
        pool = self.pool
        self.merge_finished(stats)
        running = pool.keyed.get(key)
        while running is not None and running.state == RUNNING and pool.run_waiting_speculation(caller):
            stats.speculative += 1  # while a thread simulates this one, the caller simulates the next guesses
        task = pool.take(key)
        if task is None:
            return None
        self.merge_finished(stats)  # its counters too
        stats.speculative_used += 1
        return task.result

    def take(self, key: Hashable, stats: RolloutStats) -> Transition | None:
        """The finished speculative result of ``key`` (waited for if running), None if there is none."""
        task = self.pool.take(key) if self.pool is not None else None
        if task is None:
            return None
        stats.speculative_used += 1
        return task.result

    def begin_speculation(self, stats: RolloutStats) -> ThreadPool | None:
        """A new round of guesses: the waiting guesses of the last round are dropped. The pool to submit
        to, or None while the threads get too little of a core (then every 16th round is a probe)."""
        pool = self.started()
        self.merge_finished(stats)
        pool.withdraw_speculation()
        self._calls += 1
        if _CORE_SHARE[0] < SPECULATION_MIN_SHARE and self._calls % SPECULATION_PROBE_EVERY:
            return None  # the rollout threads get too little of a core (other work on the cores): probe now and then
        return pool

    def end_speculation(self, stats: RolloutStats) -> None:
        """Drop the waiting guesses, stop the running ones at their next chunk check (finished results
        are kept for a later request)."""
        if self.pool is not None:
            self.pool.cancel_speculation()
            self.merge_finished(stats)

    def side_by_side(self, jobs: Sequence[Job], caller: RolloutContext, stats: RolloutStats) -> list[Transition]:
        """Run ``jobs`` side by side: the calling thread runs the first in ``caller``, the rollout threads the
        others (ahead of any speculation); one not started when the caller gets to it is run by the caller."""
        pool = self.started()
        tasks = [Task(job) for job in jobs[1:]]
        for task in reversed(tasks):
            pool.submit(task, front=True)
        first = jobs[0](caller) if jobs else None
        index = {id(t): k for k, t in enumerate(tasks)}
        while (t := pool.steal(tasks)) is not None:  # the caller takes the batch's last waiting ones
            t.result = jobs[1 + index[id(t)]](caller)
        for t in tasks:
            pool.claim(t)
        self.merge_finished(stats)
        results = ([first] if first is not None else []) + [t.result for t in tasks]
        done = [r for r in results if r is not None]
        if len(done) != len(jobs):
            raise RolloutError("the rollout threads were stopped before a batch finished")
        return done

    def close(self) -> None:
        """Stop the threads (if any were started)."""
        if self.pool is not None:
            self.pool.close()
            self.pool = None
