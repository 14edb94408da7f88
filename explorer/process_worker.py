"""The model in a child process, so the UI never shares the GIL with it.

``ProcessWorker`` is a ``Worker`` (same slots, versions, lanes, pacing and results) whose jobs are
forwarded to a child process that owns the ``Session``.  Each lane has its own pipe into the child
and its own thread there, so a map build never holds up a motion on either side.  Requests and
results are the plain data of ``explorer.requests``; they cross the pipe between these two
processes of ours only (nothing read from a file is unpickled).

Messages, child -> UI, for one job: ("progress", fraction, text), ("post", value, stage, tag), then
one of ("final", value, tag), ("error", text, tag) or ("cancelled", tag).  Cancellation (a newer
request of the kind is waiting) and shutdown reach the child through a shared byte per kind.

If the child dies (a crash in native code, the OOM killer, a kill), every job in flight ends with
an error result saying so, the child is started again and the last checkpoint that loaded is
loaded again in it before anything else runs.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import threading
import traceback
from pathlib import Path

from modi import ModiError

from .worker import Result, Worker, WorkerClosing, cancelled_marker

POLL_S = 0.02  # how often a waiting lane looks at cancellation and at the child being alive
CANCEL, CLOSING = 1, 2  # values of a kind's shared flag


def child_threads() -> int:
    """Torch threads in the child: all cores but one, which stays with the UI (at most 4)."""
    return max(1, min(4, (os.cpu_count() or 2) - 1))


# ------------------------------------------------------------------------------- child side
class ChildContext:
    """What a job sees in the child: the same post / progress / cancelled / tag as JobContext."""

    def __init__(self, conn, flags, index: int, version: int = 0):
        self.conn, self.flags, self.index, self.version = conn, flags, index, version
        self.tag = ""

    def post(self, value, stage: str) -> None:
        self.conn.send(("post", value, stage, self.tag))

    def progress(self, fraction: float, message: str) -> None:
        if self.flags[self.index] == CLOSING:
            raise WorkerClosing()
        self.conn.send(("progress", float(fraction), str(message)))

    def cancelled(self) -> bool:
        return self.flags[self.index] != 0

    def closing(self) -> bool:
        return self.flags[self.index] == CLOSING


def describe_exception(exc: BaseException) -> str:
    """ModiError messages verbatim; anything else with its type and last traceback lines."""
    if isinstance(exc, ModiError):
        return str(exc)
    last = traceback.format_exc().strip().splitlines()[-3:]
    return f"{type(exc).__name__}: {exc} ({' | '.join(last)})"


def serve_lane(conn, jobs: dict, kinds: list[str], flags) -> None:
    """Run the jobs that arrive on one lane's pipe until the UI side closes it."""
    while True:
        try:
            kind, version, payload = conn.recv()
        except (EOFError, OSError):
            return
        ctx = ChildContext(conn, flags, kinds.index(kind), version)
        try:
            value = jobs[kind][1](payload, ctx)
            msg = ("cancelled", ctx.tag) if value is cancelled_marker() else ("final", value, ctx.tag)
        except WorkerClosing:
            msg = ("cancelled", ctx.tag)
        except Exception as exc:  # reported to the UI, the child goes on
            msg = ("error", describe_exception(exc), ctx.tag)
        try:
            conn.send(msg)
        except (EOFError, OSError, BrokenPipeError):
            return
        except Exception as exc:  # the result could not be pickled: a bug, reported as one
            conn.send(("error", f"{kind}: the result could not be sent to the UI ({type(exc).__name__}: {exc})",
                       ctx.tag))


def child_main(conns: dict, kinds: list[str], flags, threads: int, embed_server: bool, replay) -> None:
    """The child process: a Session, the last good checkpoint loaded again, one thread per lane."""
    import torch
    from threadpoolctl import threadpool_limits

    from .jobs import Session, session_jobs

    threadpool_limits(1)
    torch.set_num_threads(threads)
    session = Session(embed_server=embed_server)
    jobs = session_jobs(session)
    if replay is not None:
        try:
            jobs["load"][1](replay, ChildContext(_NullConn(), flags, kinds.index("load")))
        except Exception:
            pass  # it loaded before; if it cannot now, the next load request says why
    lanes = [threading.Thread(target=serve_lane, args=(conn, jobs, kinds, flags), daemon=True)
             for conn in conns.values()]
    for t in lanes:
        t.start()
    for t in lanes:
        t.join()
    session.close()


class _NullConn:
    def send(self, msg) -> None:
        pass


# ------------------------------------------------------------------------------- UI side
class ModelProcess:
    """The child process and its pipes; started again (with the last good load) when it dies."""

    def __init__(self, lanes: list[str], kinds: list[str], embed_server: bool = True):
        self.lanes, self.kinds, self.embed_server = lanes, kinds, embed_server
        self._mp = mp.get_context("spawn")  # not fork: the UI process holds GL and torch threads
        self.flags = self._mp.RawArray("b", len(kinds))
        self._lock = threading.Lock()
        self.generation = 0
        self.restarts = 0
        self.last_load = None
        self.closed = False
        self.notices: list[str] = []  # one line per death of the child, for the UI
        self._start()

    def _start(self) -> None:
        pairs = {lane: self._mp.Pipe() for lane in self.lanes}
        self.conns = {lane: a for lane, (a, b) in pairs.items()}
        child_ends = {lane: b for lane, (a, b) in pairs.items()}
        self.proc = self._mp.Process(
            target=child_main, name="modi-explorer-model", daemon=True,
            args=(child_ends, self.kinds, self.flags, child_threads(), self.embed_server, self.last_load))
        self.proc.start()
        for b in child_ends.values():
            b.close()

    def connection(self, lane: str):
        """(pipe, generation) of the live child, started again first if it died."""
        with self._lock:
            if self.closed:
                raise WorkerClosing()
            if not self.proc.is_alive():
                self._restart_locked()
            return self.conns[lane], self.generation

    def died(self, generation: int) -> None:
        """Called by a lane that lost the child: start it again once per death."""
        with self._lock:
            if generation == self.generation and not self.closed:
                self._restart_locked()

    def lost(self, kind: str, generation: int) -> str:
        """The error of a job that was running when the child died (which is then started again)."""
        self.died(generation)
        return f"{kind}: lost when the model process stopped; repeat it"

    def take_notices(self) -> list[str]:
        with self._lock:
            out, self.notices = self.notices, []
        return out

    def alive(self, generation: int) -> bool:
        with self._lock:
            return generation == self.generation and self.proc.is_alive()

    def _restart_locked(self) -> None:
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join(5)
        code = self.proc.exitcode
        how = f"exit code {code}" if code is None or code >= 0 else f"signal {-code}"
        again = f" and loaded {Path(self.last_load.path).name} again" if self.last_load is not None else ""
        self.notices.append(f"the model process stopped ({how}); it was started again{again}")
        for c in self.conns.values():
            c.close()
        for i in range(len(self.kinds)):
            self.flags[i] = 0
        self.generation += 1
        self.restarts += 1
        self._start()

    def close(self, timeout: float = 5.0) -> None:
        with self._lock:
            self.closed = True
            for i in range(len(self.kinds)):
                self.flags[i] = CLOSING
            for c in self.conns.values():
                c.close()  # each lane thread in the child sees EOF and ends
        self.proc.join(timeout)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join(timeout)


class RemoteJob:
    """fn(payload, ctx) for the Worker: runs job ``kind`` in the child and relays what it sends."""

    def __init__(self, host: ModelProcess, kind: str, lane: str):
        self.host, self.kind, self.lane = host, kind, lane
        self.index = host.kinds.index(kind)

    def __call__(self, payload, ctx):
        host = self.host
        conn, gen = host.connection(self.lane)
        host.flags[self.index] = 0
        try:
            conn.send((self.kind, ctx.version, payload))
        except (EOFError, OSError, BrokenPipeError):
            raise ModiError(host.lost(self.kind, gen)) from None
        while True:
            if ctx.closing():
                raise WorkerClosing()
            host.flags[self.index] = CANCEL if ctx.cancelled() else 0
            try:
                ready = conn.poll(POLL_S)
                msg = conn.recv() if ready else None
            except (EOFError, OSError):
                raise ModiError(host.lost(self.kind, gen)) from None
            if msg is None:
                if not host.alive(gen):
                    raise ModiError(host.lost(self.kind, gen))
                continue
            what = msg[0]
            if what == "progress":
                ctx.progress(msg[1], msg[2])
                continue
            ctx.tag = msg[-1]
            if what == "post":
                ctx.post(msg[1], msg[2])
            elif what == "final":
                if self.kind == "load":
                    host.last_load = payload
                return msg[1]
            elif what == "error":
                raise ModiError(msg[1])
            else:
                return cancelled_marker()


class ProcessWorker(Worker):
    """A Worker whose jobs (explorer.jobs.JOBS) run in one child process (see the module docstring).
    ``restarts`` counts the child's restarts after a death; ``kill_child()`` is for tests."""

    def __init__(self, rest: dict | None = None, embed_server: bool = True, jobs: dict | None = None):
        from .jobs import JOBS

        jobs = dict(jobs or JOBS)
        kinds = list(jobs)
        lanes = sorted({lane for lane, _ in jobs.values()})
        self.host = ModelProcess(lanes, kinds, embed_server)
        super().__init__({k: (lane, RemoteJob(self.host, k, lane)) for k, (lane, _) in jobs.items()}, rest=rest)

    def poll(self) -> list[Result]:
        """Results as Worker.poll, then one ``worker`` error result per death of the child."""
        return super().poll() + [Result("worker", 0, None, msg) for msg in self.host.take_notices()]

    @property
    def restarts(self) -> int:
        return self.host.restarts

    @property
    def child_pid(self) -> int | None:
        return self.host.proc.pid

    def kill_child(self) -> None:
        """SIGKILL the model process (what a crash in native code looks like from here)."""
        self.host.proc.kill()

    def close(self, timeout: float = 10.0) -> None:
        for i in range(len(self.host.kinds)):
            self.host.flags[i] = CLOSING  # jobs running in the child stop at their next progress report
        super().close(timeout)
        self.host.close()
