"""Where independent tasks run: ``local`` (this process, or ``jobs`` worker processes) or
``ray`` (tasks on a Ray cluster: an in-process instance, or an existing cluster at
``address``).

A task is ``fn(args)`` for a module-level ``fn`` (so that workers can import it). Results
come back in the order of the arguments whatever the order the tasks finish in, so a run
gives the same output on either backend. On Ray a task that raises is reported (with what
it was doing, e.g. its seeds) and submitted once more; one that fails twice stops the run
with an error naming it, after the other tasks have finished: a run is never silently short
of results. Ray is an optional dependency (``pip install ".[ray]"``); ``local`` never
imports it.
"""

from __future__ import annotations

import multiprocessing as mp
import sys
from collections.abc import Callable, Sequence
from typing import Any

BACKENDS = ("local", "ray")
RETRIES = 1
"""Times a failed Ray task is submitted again."""


def _say(msg: str) -> None:
    print(f"aerial-recovery: {msg}", file=sys.stderr)


def import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise ValueError("--backend ray needs Ray: pip install '.[ray]'") from None
    return ray


class Backend:
    """Runs batches of tasks; use as a context manager (``with Backend("ray") as b``) so that
    a Ray instance this object started is shut down afterwards (one it found running, e.g.
    the caller's ``ray.init``, is left alone)."""

    def __init__(self, name: str = "local", jobs: int = 1, address: str | None = None,
                 say: Callable[[str], None] = _say) -> None:
        if name not in BACKENDS:
            raise ValueError(f"--backend must be one of {', '.join(BACKENDS)}, got {name!r}")
        if not isinstance(jobs, int) or jobs < 1:
            raise ValueError(f"--jobs must be an integer >= 1, got {jobs!r}")
        if address is not None and name != "ray":
            raise ValueError("--address applies to --backend ray only")
        self.name, self.jobs, self.address, self.say = name, jobs, address, say
        self._started = False
        self.retried: list[str] = []
        """What was retried (the descriptions of the tasks that failed once)."""
        if name == "ray":
            import_ray()

    def __enter__(self) -> Backend:
        if self.name == "ray":
            ray = import_ray()
            if not ray.is_initialized():
                kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False,
                                          "logging_level": "warning"}
                if self.address is None and self.jobs > 1:
                    kwargs["num_cpus"] = self.jobs
                try:
                    ray.init(address=self.address, **kwargs)
                except (ConnectionError, RuntimeError, ValueError) as e:
                    where = self.address or "a new local instance"
                    raise ValueError(f"cannot start Ray at {where}: {e}") from None
                self._started = True
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._started:
            import_ray().shutdown()
            self._started = False

    @property
    def workers(self) -> int:
        """Tasks that can run at once: ``jobs`` locally, the cluster's CPUs on Ray."""
        if self.name == "local":
            return self.jobs
        return max(1, int(import_ray().cluster_resources().get("CPU", 1)))

    def map(self, fn: Callable[[Any], Any], args: Sequence[Any],
            progress: Callable[[Any], None] | None = None,
            describe: Callable[[Any], str] = repr, cpus: float = 1.0) -> list[Any]:
        """``[fn(a) for a in args]``, run on this backend; ``progress(result)`` is called as
        each task finishes (in the order they finish on Ray, in order locally)."""
        if self.name == "ray":
            return self._ray_map(fn, args, progress, describe, cpus)
        if self.jobs <= 1 or len(args) <= 1:
            out = []
            for a in args:
                out.append(fn(a))
                if progress:
                    progress(out[-1])
            return out
        out = []
        with mp.get_context("spawn").Pool(min(self.jobs, len(args))) as pool:
            for r in pool.imap(fn, args):
                out.append(r)
                if progress:
                    progress(r)
        return out

    def _ray_map(self, fn: Callable[[Any], Any], args: Sequence[Any],
                 progress: Callable[[Any], None] | None, describe: Callable[[Any], str],
                 cpus: float) -> list[Any]:
        ray = import_ray()
        if not ray.is_initialized():
            raise RuntimeError("Backend('ray').map outside its 'with' block")
        remote = ray.remote(num_cpus=cpus, max_retries=0)(fn)
        pending = {remote.remote(a): (i, 0) for i, a in enumerate(args)}
        results: list[Any] = [None] * len(args)
        failed: list[str] = []
        while pending:
            done, _ = ray.wait(list(pending), num_returns=1)
            ref = done[0]
            i, tries = pending.pop(ref)
            try:
                results[i] = ray.get(ref)
            except Exception as e:  # noqa: BLE001  (a task's error, or Ray's: worker lost)
                cause = str(e).strip().splitlines()[-1] if str(e).strip() else type(e).__name__
                if tries < RETRIES:
                    self.say(f"task {describe(args[i])} failed ({cause}); retrying")
                    self.retried.append(describe(args[i]))
                    pending[remote.remote(args[i])] = (i, tries + 1)
                else:
                    self.say(f"task {describe(args[i])} failed again ({cause})")
                    failed.append(f"{describe(args[i])}: {cause}")
                continue
            if progress:
                progress(results[i])
        if failed:
            raise RuntimeError(f"{len(failed)} of {len(args)} task(s) failed twice on Ray "
                               f"(the run is incomplete): {'; '.join(failed)}")
        return results

