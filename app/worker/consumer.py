"""huey's consumer, fitted to planning jobs (two changes, by subclassing):

* Worker processes are not daemonic: the planner's re-solve pool forks from
  the worker, and a daemonic process may not have children.
* SIGTERM in a worker stops a running review cooperatively (its stop
  criterion fires, so the re-solve pool is cancelled too, within one stop
  check) instead of raising KeyboardInterrupt in the middle of it; the job
  then goes back to queued and huey's SIGNAL_INTERRUPTED puts the task back
  in the queue.  Outside a review, huey's own handler is kept.
"""

from __future__ import annotations

import signal

from huey.consumer import Consumer, ProcessEnvironment

from . import planning


class PlanningProcessEnvironment(ProcessEnvironment):
    def create_process(self, runnable, name):
        p = self.mp.Process(target=runnable, name=name)
        p.daemon = False
        return p

    def init_child(self, process):
        super().init_child(process)
        hueys = signal.getsignal(self.interrupt)

        def interrupt(signum, frame):
            if planning.interrupt_active_run():
                return  # the review stops at its next check; the job is re-queued
            if callable(hueys):
                hueys(signum, frame)

        signal.signal(self.interrupt, interrupt)


class PlanningConsumer(Consumer):
    def get_environment(self, worker_type):
        if worker_type == "process":
            return PlanningProcessEnvironment(self._graceful_sig, self._interrupt_sig)
        return super().get_environment(worker_type)
