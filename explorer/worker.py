"""Background jobs with versioned requests: the UI submits, never waits.

Each request kind (``load``, ``motion``, ``map``, ``export``) has one pending slot: a new request
replaces an unstarted older one (the older is *dropped*), so only the newest pending request per
kind runs.  Kinds run on lanes (one thread each): ``fast`` (load, motion, export: tens of ms) and
``slow`` (map: seconds), so a slow map never delays a motion.  Every result carries the version of
its request; a job may post intermediate results (``stage``) and progress before it finishes, and
can ask ``ctx.cancelled()`` whether a newer request of its kind is waiting.

    w = Worker({"motion": ("fast", fn)});  v = w.submit("motion", payload);  ...;  w.poll()

The explorer's payloads are the typed requests of ``explorer.requests`` (``submit_request``).
``explorer.process_worker.ProcessWorker`` is this Worker with every job run in a child process.
"""

from __future__ import annotations

import threading
import time
import traceback
from dataclasses import dataclass
from typing import Any, Callable

from modi import ModiError


@dataclass
class Result:
    kind: str
    version: int
    value: Any = None
    error: str | None = None
    stage: str = "final"  # 'final' or an intermediate stage name
    seconds: float = 0.0  # from submit to this result
    tag: str = ""  # e.g. the checkpoint hash the result belongs to


class WorkerClosing(Exception):
    """Raised inside a job by ctx.progress() once Worker.close() was called."""


class JobContext:
    """Handed to a job: post intermediate results, report progress, check for cancellation."""

    def __init__(self, worker: "Worker", kind: str, version: int, submitted: float):
        self.worker, self.kind, self.version, self.submitted = worker, kind, version, submitted
        self.tag = ""

    def post(self, value, stage: str) -> None:
        self.worker._emit(Result(self.kind, self.version, value, None, stage,
                                 time.perf_counter() - self.submitted, self.tag))

    def progress(self, fraction: float, message: str) -> None:
        """Report progress; raises WorkerClosing when the worker shuts down (jobs stop there)."""
        with self.worker._lock:
            if self.worker._closing:
                raise WorkerClosing()
            self.worker.progress[self.kind] = (float(fraction), str(message))

    def cancelled(self) -> bool:
        with self.worker._lock:
            return self.kind in self.worker._pending or self.worker._closing

    def closing(self) -> bool:
        """True once Worker.close() was called."""
        with self.worker._lock:
            return self.worker._closing


class Worker:
    """handlers: kind -> (lane, fn(payload, ctx) -> value).  Exceptions become error results
    (ModiError messages verbatim, anything else with its type and last traceback line)."""

    def __init__(self, handlers: dict[str, tuple[str, Callable]], priority=("load", "motion", "export", "map"),
                 rest: dict[str, float] | None = None):
        """rest: kind -> factor f; after a job of that kind took d seconds the next one starts no
        sooner than f·d later, so a continuous stream (a slider drag) leaves the CPU to the UI."""
        self.handlers = dict(handlers)
        self.priority = [k for k in priority if k in self.handlers] + [k for k in self.handlers if k not in priority]
        self._lock = threading.Lock()
        self._cv = threading.Condition(self._lock)
        self._pending: dict[str, tuple[int, Any, float]] = {}
        self._running: dict[str, int] = {}
        self._results: list[Result] = []
        self._version = 0
        self._closing = False
        self.rest = dict(rest or {})
        self._not_before: dict[str, float] = {}
        self.progress: dict[str, tuple[float, str]] = {}
        self.results_ready = threading.Event()  # set whenever a result is posted
        self.ran: dict[str, list[int]] = {k: [] for k in self.handlers}
        self.dropped: dict[str, int] = {k: 0 for k in self.handlers}
        self._threads = []
        for lane in sorted({lane for lane, _ in self.handlers.values()}):
            kinds = [k for k in self.priority if self.handlers[k][0] == lane]
            t = threading.Thread(target=self._loop, args=(kinds,), name=f"explorer-{lane}", daemon=True)
            t.start()
            self._threads.append(t)

    # ------------------------------------------------------------------ UI side
    def submit(self, kind: str, payload: Any = None) -> int:
        """Queue a request (replacing an unstarted one of the same kind); returns its version."""
        if kind not in self.handlers:
            raise ModiError(f"worker: unknown request kind {kind!r}")
        with self._cv:
            self._version += 1
            if kind in self._pending:
                self.dropped[kind] += 1
            self._pending[kind] = (self._version, payload, time.perf_counter())
            self._cv.notify_all()
            return self._version

    def submit_request(self, request) -> int:
        """submit(request.kind, request) for a typed request (explorer.requests)."""
        return self.submit(request.kind, request)

    def poll(self) -> list[Result]:
        """Results (intermediate and final) that arrived since the last poll, oldest first."""
        with self._lock:
            out, self._results = self._results, []
            self.results_ready.clear()
        return out

    def busy(self, kind: str | None = None) -> bool:
        with self._lock:
            kinds = [kind] if kind else list(self.handlers)
            return any(k in self._pending or k in self._running for k in kinds)

    def wait_idle(self, timeout: float = 30.0, kind: str | None = None) -> bool:
        """Block until nothing (of kind) is pending or running (for tests and headless use)."""
        end = time.monotonic() + timeout
        while self.busy(kind):
            if time.monotonic() > end:
                return False
            time.sleep(0.005)
        return True

    def close(self, timeout: float = 10.0) -> None:
        with self._cv:
            self._closing = True
            self._pending.clear()
            self._cv.notify_all()
        for t in self._threads:
            t.join(timeout)

    # ------------------------------------------------------------------ worker side
    def _emit(self, result: Result) -> None:
        with self._lock:
            self._results.append(result)
            self.results_ready.set()

    def _loop(self, kinds: list[str]) -> None:
        while True:
            with self._cv:
                while True:
                    if self._closing:
                        return
                    now = time.perf_counter()
                    ready = [k for k in kinds if k in self._pending and self._not_before.get(k, 0.0) <= now]
                    if ready:
                        break
                    waits = [self._not_before[k] - now for k in kinds if k in self._pending]
                    self._cv.wait(min(waits) if waits else 0.5)
                kind = ready[0]
                version, payload, submitted = self._pending.pop(kind)
                self._running[kind] = version
                self.ran[kind].append(version)
                self.progress[kind] = (0.0, "")
            started = time.perf_counter()
            ctx = JobContext(self, kind, version, submitted)
            fn = self.handlers[kind][1]
            res, err = None, None
            try:
                value = fn(payload, ctx)
            except WorkerClosing:
                value = _CANCELLED
            except ModiError as exc:
                value, err = None, str(exc)
            except Exception as exc:  # a bug or an environment problem: report, keep the worker alive
                last = traceback.format_exc().strip().splitlines()[-3:]
                value, err = None, f"{type(exc).__name__}: {exc} ({' | '.join(last)})"
            if value is not _CANCELLED:
                res = Result(kind, version, value, err, "final", time.perf_counter() - submitted, ctx.tag)
            with self._lock:
                if kind in self.rest:
                    end = time.perf_counter()
                    self._not_before[kind] = end + self.rest[kind] * (end - started)
                self._running.pop(kind, None)
                self.progress.pop(kind, None)
                if res is not None:
                    self._results.append(res)
                    self.results_ready.set()


_CANCELLED = object()


def cancelled_marker():
    """Return this from a job that noticed ``ctx.cancelled()``: no result is posted."""
    return _CANCELLED
