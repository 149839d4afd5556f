"""Collection in processes beside the learner that is still deterministic, so a killed run resumes bit for bit.

TorchRL's `MultiAsyncCollector` overlaps collection and learning, but its workers act with whatever weights have
arrived when they start a batch, so two runs with one seed differ. Here the hand-over is fixed instead: batch
k + 2 is collected with the weights (and epsilon) the learner had right after its updates on batch k, whichever
side is faster. The learner updates on batch k while the workers collect batch k + 1, so both cores work, and
every batch is a function of the seed alone.

Each worker is a process running TorchRL's `Collector` on its own worlds (`make_env(..., seed=seed + i)`) and
collects `frames_per_batch / workers` frames of every batch; the batch joins the workers' parts along the worlds.
`state_dict()` (at a batch boundary) holds the batches already asked for and each worker's worlds, carried step
and random generator; a collector built with it carries on as the one it came from.
"""

from __future__ import annotations

import contextlib
import copy
import signal
from collections import deque
from collections.abc import Callable, Iterator

import torch
import torch.multiprocessing as mp
from tensordict import TensorDict, TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.collectors import Collector

AHEAD = 2  # batches asked for before the first update: the workers run one batch ahead of the learner
SLOTS = AHEAD + 1  # shared batch buffers per worker: the one the learner reads, and those asked for after it


# Messages: torch's reduction sends a tensor as a handle to shared memory, so tensors are shared once and then
# named by slot: batches go through `SLOTS` buffers per worker, weights through `SLOTS` shared copies (the copy
# for batch j is written when j is asked for, over that of batch j - SLOTS, which the workers loaded before
# collecting batch j - SLOTS, already received). Messages stay small, so neither side blocks on a full pipe.


def collect_in_worker(connection, make_env: Callable, policy: TensorDictModuleBase, frames: int, seed: int) -> None:
    """A worker: build the worlds, then answer the learner's messages in order until it stops or goes away."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C reaches the learner, which stops its workers
    torch.manual_seed(seed)  # exploration draws from the process's generator: seeded like the worlds
    env = make_env()
    collector = Collector(
        env, policy, frames_per_batch=frames, total_frames=-1, split_trajs=False, trust_policy=True,
        auto_register_policy_transforms=False,
    )  # fmt: skip
    batches, slots, weight_slots = iter(collector), None, None
    try:
        while True:
            kind, payload = connection.recv()
            if kind == "collect":  # the weights and epsilon to act with, then one batch into the slot named
                slot, shared = payload
                weight_slots = shared if shared is not None else weight_slots  # sent with the first request
                policy.load_state_dict(weight_slots[slot])
                batch = next(batches)
                if slots is None:  # the first batch: the buffers, shared with the learner once
                    slots = [batch.clone().share_memory_() for _ in range(SLOTS)]
                    connection.send((slot, slots))
                slots[slot].update_(batch)
                connection.send((slot, None))
            elif kind == "snapshot":
                carrier = collector._carrier.clone().to_dict()  # TorchRL has no public getter for the carried step
                snapshot = {"world": env.world.snapshot(), "carrier": carrier, "rng": torch.get_rng_state()}
                connection.send(snapshot)
            elif kind == "restore":
                env.world.restore(payload["world"])
                collector._carrier.update(TensorDict.from_dict(payload["carrier"], batch_size=env.batch_size))
                torch.set_rng_state(payload["rng"])
                connection.send(True)
            else:
                break
    except (EOFError, OSError):  # a closed pipe, or weights whose sender died before they were fetched
        pass  # the learner is gone (killed): so is this worker
    finally:
        with contextlib.suppress(Exception):
            collector.shutdown()


@contextlib.contextmanager
def default_start_method(method: str) -> Iterator[None]:
    """The process-wide default start method set to `method` meanwhile: a spawned process first adopts its
    parent's default, and inside a joblib (loky) worker that is 'loky', which a fresh interpreter cannot find."""
    inherited = mp.get_start_method(allow_none=True)
    mp.set_start_method(method, force=True)
    try:
        yield
    finally:
        mp.set_start_method(inherited, force=True)


class PipelinedCollector:
    """Batches of `frames_per_batch` frames from `len(env_factories)` worker processes, as an iterator over
    `total_frames`; call `update_policy_weights_()` after each round of updates (it asks for the next batch)."""

    def __init__(
        self,
        env_factories: list[Callable],
        policy: TensorDictModuleBase,
        frames_per_batch: int,
        total_frames: int,
        seed: int = 0,
        state: dict | None = None,
    ) -> None:
        workers = len(env_factories)
        if frames_per_batch % workers:
            raise ValueError(f"frames_per_batch {frames_per_batch} does not split over {workers} workers")
        self.policy, self.batches_left = policy, -(-total_frames // frames_per_batch)
        context = mp.get_context("spawn")
        self.connections, self.processes = [], []
        for i, make_env in enumerate(env_factories):
            mine, theirs = context.Pipe()
            # its own copy: pickled for the process, a policy's tensors would go as shared memory, the learner's own
            own = copy.deepcopy(policy)
            args = (theirs, make_env, own, frames_per_batch // workers, seed + i)
            process = context.Process(target=collect_in_worker, args=args, daemon=True)
            with default_start_method("spawn"):
                process.start()
            theirs.close()
            self.connections.append(mine)
            self.processes.append(process)
        self.pending: deque[TensorDictBase] = deque()  # collected, not yet handed to the learner
        self.in_flight = self.asked = 0  # asked for and not yet received; asked for in all
        self.slots: list[list[TensorDictBase] | None] = [None] * workers
        self.weight_slots: list[dict[str, torch.Tensor]] | None = None  # shared with the workers on the first ask
        if state is None:
            for _ in range(min(AHEAD, self.batches_left)):
                self._ask()
        else:
            self.load_state_dict(state)

    def _ask(self) -> None:
        weights, slot, shared = self.policy.state_dict(), self.asked % SLOTS, None
        if self.weight_slots is None:
            copies = [{name: value.detach().clone() for name, value in weights.items()} for _ in range(SLOTS)]
            self.weight_slots = shared = [{name: v.share_memory_() for name, v in c.items()} for c in copies]
        with torch.no_grad():
            for name, value in weights.items():
                self.weight_slots[slot][name].copy_(value)
        for connection in self.connections:
            connection.send(("collect", (slot, shared)))
        self.asked += 1
        self.in_flight += 1

    def _receive(self) -> TensorDictBase:
        parts = []
        for i, connection in enumerate(self.connections):
            try:
                slot, slots = connection.recv()
                if slots is not None:
                    self.slots[i] = slots
                    slot, _ = connection.recv()
                parts.append(self.slots[i][slot])  # read before SLOTS - 1 further batches are asked for
            except (EOFError, ConnectionResetError):
                self.processes[i].join(timeout=5)
                code = self.processes[i].exitcode
                raise RuntimeError(f"collector process {i} ended unexpectedly (exit code {code})") from None
        self.in_flight -= 1
        return parts[0] if len(parts) == 1 else torch.cat(parts, dim=0)

    def __iter__(self) -> Iterator[TensorDictBase]:
        while self.batches_left > 0:
            batch = self.pending.popleft() if self.pending else self._receive()
            self.batches_left -= 1
            yield batch

    def update_policy_weights_(self) -> None:
        """Ask for the next batch with the policy as it is now (the learner's weights and epsilon)."""
        if len(self.pending) + self.in_flight < self.batches_left:
            self._ask()

    def state_dict(self) -> dict:
        """At a batch boundary: the batches asked for (collected now, if still in flight) and each worker's state."""
        while self.in_flight:
            self.pending.append(self._receive().clone())  # out of the shared buffers, which later batches reuse
        for connection in self.connections:
            connection.send(("snapshot", None))
        workers = [connection.recv() for connection in self.connections]
        pending = [{"data": batch.to_dict(), "batch_size": list(batch.batch_size)} for batch in self.pending]
        return {"pending": pending, "workers": workers}

    def load_state_dict(self, state: dict) -> None:
        for connection, worker in zip(self.connections, state["workers"], strict=True):
            connection.send(("restore", worker))
        for connection in self.connections:
            connection.recv()
        self.pending = deque(TensorDict.from_dict(b["data"], batch_size=b["batch_size"]) for b in state["pending"])

    def shutdown(self) -> None:
        for connection in self.connections:
            with contextlib.suppress(OSError):
                connection.send(("stop", None))
        for process in self.processes:
            process.join(timeout=10)
            if process.is_alive():
                process.terminate()
                process.join(timeout=5)
        for connection in self.connections:
            connection.close()
