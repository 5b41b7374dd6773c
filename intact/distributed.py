"""Task-per-rank training of a shared-encoder cell over `torch.distributed` (issue 17).

The paper's multitask preset is one job over all four datasets; its release runs one task per
rank. Here rank r trains the tasks k with k % world == r, and every rank holds the whole
model:

* every rank draws every task's batch indices and random numbers in the one-process order
  (cheap: indices and small generator draws), so the cell sees the same batches and SIGReg
  projections as one process would;
* dropout masks come from a generator keyed by (seed, step, task) for each task's forward
  pass (`intact.models.attention.dropout_keyed`), in one process as on a rank, so a rank
  that skips the other tasks' forward passes still draws one process's masks for its own;
* the shared encoder and projector gradients are summed over the ranks (one flat all-reduce,
  in parameter order), so every rank takes the same shared step; a task head gets gradients
  only on its owner, so other ranks never step, average or decay it (AdamW skips a parameter
  without a gradient);
* at each epoch's end every rank hashes its shared state and the hashes are compared (a
  mismatch fails the job, naming every rank's hash); then each head's parameters, buffers
  (its BatchNorm statistics) and optimizer state go from its owner to every rank, so rank 0
  holds the state one process would and writes the usual checkpoint and resume state. The
  shared modules' own buffers, if any, are averaged;
* at the start every rank takes rank 0's state (fresh or resumed), so a restarted worker
  group continues from the last epoch rank 0 wrote, even where ranks share no disk.

Sums over ranks change the order of float additions against one process, so a cell trained
on N > 1 ranks has its own bytes: the worker count enters the job's config (and id) then.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass
from typing import Any

import torch
import torch.distributed as dist


@dataclass(frozen=True)
class TaskRanks:
    """This process's place in the group: rank `rank` of `world`, over an initialised default
    process group (gloo on CPU, NCCL on GPU)."""

    rank: int
    world: int

    def owns(self, task_index: int) -> bool:
        return task_index % self.world == self.rank

    def owner(self, task_index: int) -> int:
        return task_index % self.world

    @property
    def writer(self) -> bool:
        """Rank 0 writes the metrics, checkpoints and resume state."""
        return self.rank == 0

    def check(self, tasks: int) -> None:
        if not 1 <= self.world <= tasks:
            raise ValueError(
                f"{self.world} ranks for {tasks} tasks: task-per-rank training needs at most "
                "one rank per task"
            )
        if not dist.is_initialized() or dist.get_world_size() != self.world:
            raise RuntimeError(f"no process group of {self.world} ranks is initialised")

    def from_writer(self, obj: Any) -> Any:
        """Rank 0's `obj` on every rank."""
        box = [obj if self.writer else None]
        dist.broadcast_object_list(box, src=0)
        return box[0]

    def gather(self, obj: Any) -> list[Any]:
        """Every rank's `obj`, in rank order."""
        out: list[Any] = [None] * self.world
        dist.all_gather_object(out, obj)
        return out

    def sum_grads(self, params: list[torch.nn.Parameter]) -> None:
        """Sums the gradients of `params` over the ranks, in place (a missing gradient counts
        as zeros): one flat buffer, so one collective per step."""
        if not params:
            return
        grads = [p.grad if p.grad is not None else torch.zeros_like(p) for p in params]
        flat = torch.cat([g.reshape(-1) for g in grads])
        dist.all_reduce(flat, op=dist.ReduceOp.SUM)
        pos = 0
        for p, g in zip(params, grads, strict=True):
            n = g.numel()
            p.grad = flat[pos : pos + n].view_as(p).clone()
            pos += n

    def check_shared(self, modules: list[torch.nn.Module], epoch: int) -> str:
        """The SHA-256 of the shared modules' state on this rank, compared with every other
        rank's: a mismatch is a failure of the job, with each rank's hash."""
        mine = state_digest(modules)
        every = self.gather(mine)
        if len(set(every)) != 1:
            ranks = ", ".join(f"rank {r}: {h}" for r, h in enumerate(every))
            raise RuntimeError(f"epoch {epoch}: the shared state differs across ranks ({ranks})")
        return mine

    def average_buffers(self, modules: list[torch.nn.Module]) -> None:
        for m in modules:
            for b in m.buffers():
                if b.is_floating_point():
                    dist.all_reduce(b, op=dist.ReduceOp.SUM)
                    b.div_(self.world)

    def share_heads(self, heads: list[torch.nn.Module], opt: torch.optim.Optimizer) -> None:
        """Each head's parameters, buffers and optimizer state from its owner to every rank
        (a head registers only its own parameters, never the shared modules)."""
        for k, head in enumerate(heads):
            own = list(head.parameters())
            payload = None
            if self.owns(k):
                payload = {
                    "state": {n: t.detach().cpu() for n, t in head.state_dict().items()},
                    "opt": [_cpu_state(opt.state.get(p, {})) for p in own],
                }
            box = [payload]
            dist.broadcast_object_list(box, src=self.owner(k))
            if self.owns(k):
                continue
            head.load_state_dict(box[0]["state"])
            for p, state in zip(own, box[0]["opt"], strict=True):
                if state:  # AdamW keeps `step` on the CPU, its moments beside the parameter
                    opt.state[p] = {n: v if n == "step" else v.to(p.device)
                                    for n, v in state.items()}  # fmt: skip


def _cpu_state(state: dict[str, Any]) -> dict[str, Any]:
    return {n: (v.detach().cpu().clone() if torch.is_tensor(v) else v) for n, v in state.items()}


def state_digest(modules: list[torch.nn.Module]) -> str:
    """SHA-256 over the modules' parameters and buffers, by name and bytes, in order."""
    h = hashlib.sha256()
    for i, m in enumerate(modules):
        for name, t in m.state_dict().items():
            h.update(f"{i}.{name}".encode())
            h.update(t.detach().cpu().contiguous().numpy().tobytes())
    return h.hexdigest()
