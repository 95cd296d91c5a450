"""Running sweep tasks on a Ray cluster (the optional ``ray`` extra).

:class:`RayExecutor` sends every task to the cluster as one Ray task and yields the outputs as
they finish (``ray.wait``), so the driver process owns the results store exactly as in a local
sweep: same records, same curves, same figure data, in completion order. Each recording is
put into the object store once and shared by its tasks, so worker nodes need the magslam-warp
package but not the recording files.

Resources: where the cluster has GPUs (and ``--device`` is not ``cpu``) each task asks for
``num_gpus=1`` and runs the engine on ``cuda:0``, which is the GPU Ray gave it (Ray sets
``CUDA_VISIBLE_DEVICES`` and, for GPU tasks, starts a fresh worker process per task); otherwise
each task asks for one CPU and runs on ``cpu``.

Failures: a task whose worker dies or whose node is lost is retried by Ray (``max_retries``);
so is one that raises a worker error (:data:`~magslam_warp.sweep.worker_task.RETRYABLE`, through
``retry_exceptions``). A :class:`MagslamError` is not retried: it is an error in the input, so
the sweep cancels what is left and stops with that one line. Failure injection for tests:
see :mod:`magslam_warp.sweep.worker_task`.
"""

from __future__ import annotations

from typing import Any, Callable, Iterable, Iterator

from magslam_warp.errors import MagslamError, MagslamRuntimeError
from magslam_warp.recording import Recording
from magslam_warp.sweep.worker_task import DEFAULT_MAX_RETRIES, RETRYABLE, execute, injection_from_env, task_label
from magslam_warp.warp_setup import quiet_warp

INSTALL_HINT = "install it with: pip install 'magslam-warp[ray]'"


def gpus_per_node(nodes) -> float:
    """The most GPUs of one live node of a cluster (``ray.nodes()``; 0 without any): the GPU tasks
    that may run at once on one host and share its memory (:attr:`~magslam_warp.sweep.tasks.SweepTask.node_tasks`)."""
    return max((float(n.get("Resources", {}).get("GPU", 0)) for n in nodes if n.get("Alive", True)), default=0.0)


def import_ray():
    """The ``ray`` module.

    Raises:
        MagslamError: Ray is not installed (the message says how to install it).
    """
    try:
        import ray
    except ImportError:
        raise MagslamError(f"sweep: --executor ray needs Ray, which is not installed; {INSTALL_HINT}") from None
    return ray


def _ray_task(task, recording: Recording, engine: Any, device: str, inject):
    """The body of one Ray task (runs on a worker)."""
    quiet_warp()
    return execute(task, recording, engine=engine, device=device, inject=inject)


class RayExecutor:
    """Runs tasks as Ray tasks on the cluster at ``address``.

    Args:
        address: Ray cluster address (``"auto"``, ``"ray://head:10001"``, ``"10.0.0.1:6379"``);
            None: the ``RAY_ADDRESS`` variable, a cluster started on this machine, or a new local
            one. Ignored when Ray is already initialised in this process.
        device: The sweep's ``--device``: ``auto`` (GPUs where the cluster has them), ``cpu``, or
            ``cuda`` (GPUs required).
        engine: Engine module stand-in (picklable; default :mod:`magslam_warp.engine`).
        max_retries: Ray retries per task (lost workers and :data:`RETRYABLE` errors).
        inject: Failure injection (default: read the environment).
    """

    def __init__(self, address: str | None = None, *, device: str = "auto", engine: Any = None,
                 max_retries: int = DEFAULT_MAX_RETRIES, inject: Any = "env"):
        self.ray = import_ray()
        if device not in ("auto", "cpu", "cuda", "cuda:0"):
            raise MagslamError(f"sweep: --device {device!r} with --executor ray: Ray assigns the GPUs; "
                               "use auto, cuda or cpu")
        self.address = address
        self.device = device
        self.engine = engine
        self.max_retries = int(max_retries)
        self.inject = injection_from_env() if inject == "env" else inject
        self._owns = False
        self._resources: dict | None = None
        self._node_gpus = 0.0

    def _connect(self) -> None:
        ray = self.ray
        if not ray.is_initialized():
            try:
                ray.init(address=self.address, logging_level="warning", log_to_driver=True)
            except ConnectionError as exc:
                raise MagslamRuntimeError(f"sweep: cannot reach the Ray cluster at {self.address or 'auto'} "
                                          f"({exc})") from None
            self._owns = True
        self._resources = dict(ray.cluster_resources())
        self._node_gpus = gpus_per_node(ray.nodes())

    @property
    def use_gpus(self) -> bool:
        if self._resources is None:
            self._connect()
        gpus = float(self._resources.get("GPU", 0))
        if self.device.startswith("cuda") and gpus < 1:
            raise MagslamError(f"sweep: --device {self.device} but the Ray cluster has no GPUs "
                               f"(resources: {self._resources}); use --device auto or cpu")
        return self.device != "cpu" and gpus >= 1

    def describe(self, config=None) -> dict:
        """What config.json records about the executor (connects to the cluster)."""
        gpu = self.use_gpus
        res = self._resources or {}
        return {"kind": "ray", "address": self.address, "gpus": float(res.get("GPU", 0)),
                "gpus_per_node": self._node_gpus,
                "cpus": float(res.get("CPU", 0)), "task_resources": {"num_gpus": 1} if gpu else {"num_cpus": 1},
                "device_class": "cuda" if gpu else "cpu"}

    def map(self, tasks: Iterable, load: Callable[[Any], Recording]) -> Iterator:
        ray = self.ray
        tasks = list(tasks)
        if not tasks:
            return
        gpu = self.use_gpus
        remote = ray.remote(_ray_task).options(
            num_gpus=1 if gpu else 0, num_cpus=1, max_retries=self.max_retries,
            retry_exceptions=list(RETRYABLE), name="magslam-sweep-task")
        device = "cuda:0" if gpu else "cpu"
        # a bounded window of submitted tasks: a task carries its runs' schedules (megabytes for
        # long recordings), so a sweep of thousands of tasks is not put into the object store at once
        slots = float(self._resources.get("GPU" if gpu else "CPU", 1))
        window = max(4, int(2 * slots))
        refs: dict[str, Any] = {}
        pending: dict[Any, int] = {}
        todo = iter(range(len(tasks)))

        def submit() -> None:
            for i in todo:
                key = tasks[i].source.path
                if key not in refs:
                    refs[key] = ray.put(load(tasks[i].source))
                pending[remote.remote(tasks[i], refs[key], self.engine, device, self.inject)] = i
                if len(pending) >= window:
                    return
        try:
            submit()
            while pending:
                ready, _ = ray.wait(list(pending), num_returns=1)
                for ref in ready:
                    i = pending.pop(ref)
                    try:
                        out = ray.get(ref)
                    except ray.exceptions.RayTaskError as exc:
                        cause = getattr(exc, "cause", None)
                        if isinstance(cause, MagslamError):
                            raise type(cause)(str(cause)) from None
                        if isinstance(cause, RETRYABLE):
                            raise MagslamRuntimeError(self._gave_up(tasks[i], f"{type(cause).__name__}: {cause}")) from None
                        raise RuntimeError(f"sweep task {task_label(tasks[i])} failed on the Ray cluster:\n{exc}") from None
                    except ray.exceptions.RayError as exc:            # worker or node lost, every retry
                        raise MagslamRuntimeError(self._gave_up(tasks[i], type(exc).__name__)) from None
                    submit()
                    yield out
        finally:
            for ref in pending:                                    # stop what is left (an error, Ctrl-C)
                ray.cancel(ref, force=True)
            if self._owns:
                ray.shutdown()
                self._owns = False
                self._resources = None

    def _gave_up(self, task, why: str) -> str:
        return (f"sweep: task {task_label(task)} failed on the Ray cluster {self.max_retries + 1} times "
                f"(last: {why.splitlines()[0] if why else 'unknown'}); finished runs are in the store, "
                "continue with --resume")
