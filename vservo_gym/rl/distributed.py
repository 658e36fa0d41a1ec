"""One engine for the sweeps: run a list of independent tasks locally (a plain loop) or as
Ray tasks on a cluster, results in the order of the arguments either way.

    >>> map_tasks(pow, [(2, 3), (3, 2)])
    [8, 9]

``ray_address`` is ``None`` (local, the default), ``"local"`` (start a Ray on this machine
with ``num_cpus`` workers, default all cores, shut down at the end), or the address of a
running cluster (``HOST:PORT`` of ``ray start --head``, ``ray://HOST:PORT`` for Ray Client,
or ``auto``).  A Ray that is already initialized in this process is used as it is.  Ray is an
extra (``pip install "vservo-gym[ray]"``); every worker needs the same install and, for the
repository's scripts (``baselines``), the repository on its ``PYTHONPATH`` (``--ray local`` puts
the package's root and the current folder there) (``fn`` is sent by reference: a top-level function of an
importable module, with picklable arguments).  Each task reserves ``task_cpus`` CPUs (Ray sets
``OMP_NUM_THREADS`` to match; the task functions here also set torch to one thread).  ``retries``
runs a task again when its worker dies (for tasks that a rerun repeats exactly); spent retries
are one :class:`DistributedError` line naming the task.
"""
from __future__ import annotations

import os
import socket
from contextlib import contextmanager
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

__all__ = ["DistributedError", "add_ray_arguments", "check_address", "cli_check", "init_local", "map_tasks", "ray_session"]


_ROOT = str(Path(__file__).resolve().parents[2])  # the folder holding vservo_gym (a checkout or site-packages)


class DistributedError(RuntimeError):
    """Ray is missing or its address is unusable; the message is one line for the CLI."""


def add_ray_arguments(parser: Any) -> None:
    """``--ray ADDRESS|local`` and ``--workers N`` on an argparse parser."""
    parser.add_argument("--ray", default=None, metavar="ADDRESS",
                        help="run the tasks on Ray: a cluster address (HOST:PORT of `ray start --head`, ray://HOST:PORT, auto) "
                             "or 'local' to start a Ray here with --workers CPUs (default: no Ray, a plain loop)")
    parser.add_argument("--workers", type=int, default=None, help="CPUs of the local Ray of --ray local (default: all cores)")


def check_address(address: str, timeout: float = 5.0) -> None:
    """Raise :class:`DistributedError` unless ``address`` is ``local``/``auto`` or a reachable ``[ray://]HOST:PORT``."""
    if address in ("local", "auto"):
        return
    hostport = address[len("ray://"):] if address.startswith("ray://") else address
    host, sep, port = hostport.rpartition(":")
    if not sep or not host or not port.isdigit():
        raise DistributedError(f"--ray {address!r}: expected HOST:PORT, ray://HOST:PORT, auto or local")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout).close()
    except OSError as exc:
        raise DistributedError(f"--ray {address!r}: no Ray head reachable there ({exc.strerror or exc}); "
                               f"start one with `ray start --head` or use --ray local") from None


def cli_check(args: Any, prog: str) -> None:
    """Before any work: with ``--ray``, Ray importable and the address usable, else a one-line
    ``PROG: error: ...`` on stderr and exit status 2 (argparse's convention)."""
    import sys

    if args.workers is not None and (args.workers < 1 or args.ray != "local"):
        msg = "--workers must be >= 1" if args.workers < 1 else "--workers needs --ray local"
    elif args.ray is None:
        return
    else:
        try:
            import ray  # noqa: F401
            check_address(args.ray)
            return
        except ImportError:
            msg = "--ray needs Ray: pip install 'vservo-gym[ray]' (ray>=2.9)"
        except DistributedError as exc:
            msg = str(exc)
    print(f"{prog}: error: {msg}", file=sys.stderr)
    raise SystemExit(2)


def init_local(num_cpus: int | None = None, log_to_driver: bool = True) -> None:
    """Start a Ray on this machine with ``num_cpus`` CPUs (default all), no dashboard, no runtime
    env, and the package's root and the current folder (where ``python -m baselines...`` finds
    the repository's scripts) on the workers' ``PYTHONPATH`` (they inherit the environment);
    ``log_to_driver=False`` keeps the workers' output out of this process's stderr."""
    import ray

    os.environ.setdefault("RAY_ENABLE_UV_RUN_RUNTIME_ENV", "0")
    paths = [p for p in os.environ.get("PYTHONPATH", "").split(os.pathsep) if p]
    extra = [p for p in dict.fromkeys([_ROOT, os.getcwd()]) if p not in paths]
    if extra:
        os.environ["PYTHONPATH"] = os.pathsep.join(extra + paths)
    ray.init(num_cpus=int(num_cpus or os.cpu_count() or 1), include_dashboard=False, log_to_driver=log_to_driver)


@contextmanager
def ray_session(address: str, num_cpus: int | None = None) -> Iterator[Any]:
    """The ``ray`` module, initialized for ``address`` (see the module docstring); shut down
    at the end when this call started it."""
    try:
        import ray
    except ImportError:
        raise DistributedError("--ray needs Ray: pip install 'vservo-gym[ray]' (ray>=2.9)") from None
    if ray.is_initialized():
        yield ray
        return
    check_address(address)
    try:
        if address == "local":
            init_local(num_cpus)
        else:
            os.environ.setdefault("RAY_ENABLE_UV_RUN_RUNTIME_ENV", "0")  # never build a runtime env from `uv run`
            ray.init(address=address)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise DistributedError(f"--ray {address!r}: cannot start or join Ray ({first})") from None
    try:
        yield ray
    finally:
        ray.shutdown()


def _system_failures(ray: Any) -> tuple[type, ...]:
    """Ray's errors of a lost worker or node (not the task's own exception): a retry can succeed."""
    names = ("WorkerCrashedError", "NodeDiedError", "OutOfMemoryError", "ObjectLostError", "OwnerDiedError", "LocalRayletDiedError")
    return tuple(getattr(ray.exceptions, n) for n in names if hasattr(ray.exceptions, n))


def map_tasks(fn: Callable[..., Any], args_list: Sequence[Sequence[Any]], ray_address: str | None = None,
              num_cpus: int | None = None, on_done: Callable[[int, Any], None] | None = None, task_cpus: float = 1,
              retries: int = 0, labels: Sequence[str] | None = None) -> list[Any]:
    """``[fn(*args) for args in args_list]``, locally or as Ray tasks (module docstring).

    ``on_done(i, result)`` is called as each task finishes (in completion order on Ray); the
    returned list is in the order of ``args_list``.  A failing task re-raises its error (Ray
    wraps it in ``RayTaskError``, which subclasses the original type) and cancels the rest.
    A task whose worker dies (killed, out of memory, node lost) is run again, up to ``retries``
    times, while the finished ones are kept: give ``retries`` only for tasks that a second run
    repeats exactly (the comparison's, deterministic given their seeds; the sweep's training
    runs, which resume their checkpoints exactly).  When the retries are spent, :class:`DistributedError`
    names the task by ``labels[i]`` (default: its index) in one line.
    """
    args_list = [tuple(a) for a in args_list]
    if ray_address is None:
        results = []
        for i, a in enumerate(args_list):
            results.append(fn(*a))
            if on_done is not None:
                on_done(i, results[-1])
        return results
    if int(retries) < 0:
        raise ValueError(f"retries must be >= 0, got {retries!r}")
    with ray_session(ray_address, num_cpus) as ray:
        remote = ray.remote(num_cpus=task_cpus, max_retries=int(retries), retry_exceptions=False)(fn)
        refs = [remote.remote(*a) for a in args_list]
        index = {ref: i for i, ref in enumerate(refs)}
        results: list[Any] = [None] * len(refs)
        pending = list(refs)
        lost, finished = _system_failures(ray), 0
        try:
            while pending:
                done, pending = ray.wait(pending, num_returns=1)
                for ref in done:
                    i = index[ref]
                    try:
                        results[i] = ray.get(ref)
                    except lost as exc:
                        what = labels[i] if labels is not None else f"task {i}"
                        first = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
                        raise DistributedError(f"{what}: its Ray worker died {int(retries) + 1} times "
                                               f"({type(exc).__name__}: {first[:160]}); {finished} of {len(refs)} "
                                               f"tasks had finished") from None
                    finished += 1
                    if on_done is not None:
                        on_done(i, results[i])
        except BaseException:
            for ref in pending:
                ray.cancel(ref, force=True)
            raise
        return results
