"""The branch and bound's partner: a forked copy that searches half of the
open list on the machine's second core (issue 10: proofs on two cores).

``Partner.fork()`` returns in both processes, ``child`` telling which is
which.  The branch and bound (``BranchAndBound.solve``, its ``split``) then
keeps every other open node by bound, the child the rest, and the two talk
through a pipe:

* the child sends each plan that improves its best, ``("inc", cost,
  actions)``, its state every ``STATUS_EVERY_S`` seconds, ``("status",
  nodes, lower_bound, open_nodes)``, and at its end ``("done", final)``;
* the parent sends each cost that improves its best, ``("inc", cost)``
  (the child prunes with it), and ``("stop",)`` when its own criteria stop
  the search (a limit, a cancellation).

Both were one search until the fork, so every node the child searches is one
the parent holds too (in its dominance lists, with its parent's times): if
the child dies (``lost``), or either reaches its half of the memory limit
(the child then stops and says so), the parent searches the child's half
again itself, alone within the whole limit.
The child ignores Ctrl-C (the parent's to handle), dies of SIGTERM (no
handler of the parent's, e.g. huey's, runs in it), stops when its parent is
gone, and never returns into the caller: its search ends in ``os._exit``.
"""

from __future__ import annotations

import multiprocessing
import os
import signal
from contextlib import contextmanager
from typing import Any, Iterator, Optional

from .stop import Clock

STATUS_EVERY_S = 0.05  # the child's state, sent at most this often
WAIT_DONE_S = 10.0  # at its end the parent waits at most this long for the child's last word

FORK_SIGNALS = {signal.SIGINT, signal.SIGTERM}


@contextmanager
def signals_held() -> Iterator[None]:
    """Ctrl-C and SIGTERM blocked while a search process forks (this one's
    or ``local.Helper``'s), so that neither reaches the child before it has
    its own handlers (``as_search_child``); one that came meanwhile reaches
    the parent once they are unblocked."""
    old = signal.pthread_sigmask(signal.SIG_BLOCK, FORK_SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)


def as_search_child() -> None:
    """In a forked search process: Ctrl-C is the parent's to handle
    (ignored), SIGTERM ends it (no handler of the parent's, e.g. huey's,
    runs), and both are unblocked again."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    signal.pthread_sigmask(signal.SIG_UNBLOCK, FORK_SIGNALS)


class Partner:
    def __init__(self, conn, child: bool, other: int):
        self.conn = conn
        self.child = child
        self.other = other  # the other process's pid
        self.lost = False  # the other process is gone (or its pipe broke)
        self.stop_asked = False  # (child) the parent asked it to stop
        self.final: Optional[dict[str, Any]] = None  # (parent) the child's last word
        # (parent) what the child last said of itself
        self.nodes = 0
        self.lower_bound = float("-inf")
        self.open_nodes = 0
        self.theirs: list = []  # (parent) the open list's entries the child took
        self.unread: list[tuple] = []  # read when a send failed, for the next receive
        self.last_status = float("-inf")  # (child) when it last sent its state

    @classmethod
    def fork(cls) -> "Partner":
        """A child process that is a copy of this one (raises OSError when
        none can be had); returns in both."""
        a, b = multiprocessing.Pipe(duplex=True)
        parent = os.getpid()
        try:
            with signals_held():
                pid = os.fork()
                if pid == 0:
                    try:
                        as_search_child()
                        a.close()
                    except BaseException:
                        os._exit(1)
                    return cls(b, True, parent)
        except OSError:
            a.close()
            b.close()
            raise
        b.close()
        return cls(a, False, pid)

    def send(self, msg: tuple) -> None:
        if self.lost:
            return
        try:
            self.conn.send(msg)
        except (OSError, ValueError):  # (ValueError: the pipe is closed)
            # the other has ended: what it sent before, its last word among
            # it, is in the pipe; read now (final, the counts), and returned
            # by the next receive
            self.unread = self.receive()
            self.lost = True

    def receive(self, wait: float = 0.0) -> list[tuple]:
        """The messages that came (waiting up to ``wait`` s for the first),
        after those read when a send failed.  Once the other is lost there
        is nothing more to read: the pipe broke (EOF) after all it sent, or
        a send failed and what it sent was read then."""
        out, self.unread = self.unread, []
        if self.lost or self.conn.closed:
            return out
        try:
            if self.conn.poll(wait):
                while True:
                    msg = self.conn.recv()
                    out.append(msg)
                    if msg[0] == "done":
                        self.final = msg[1]
                        self.nodes, self.open_nodes = msg[1]["nodes"], 0
                        self.lower_bound = msg[1]["lower_bound"]
                    elif msg[0] == "status":
                        self.nodes, self.lower_bound, self.open_nodes = msg[1:]
                    elif msg[0] == "stop":
                        self.stop_asked = True
                    if not self.conn.poll():
                        break
        except (EOFError, OSError, ValueError):
            self.lost = True
        if self.child and os.getppid() != self.other:
            self.lost = True
        return out

    def finish(self, final: dict[str, Any]) -> None:
        """(child) Its last word, then its end: it never returns."""
        try:
            self.send(("done", final))
            self.conn.close()
        finally:
            os._exit(0)

    def close(self, wait: float = WAIT_DONE_S) -> None:
        """(parent) Wait up to ``wait`` s for the child's last word (it was
        asked to stop, or it is done), then make sure it is gone."""
        if self.final is None and not self.lost:
            self.send(("stop",))
            clock = Clock()
            while self.final is None and not self.lost and clock.elapsed() < wait:
                self.receive(0.05)
        if self.final is None:
            try:
                os.kill(self.other, signal.SIGKILL)
            except OSError:
                pass
        try:
            os.waitpid(self.other, 0)
        except ChildProcessError:  # reaped already (e.g. SIGCHLD ignored)
            pass
        self.conn.close()
