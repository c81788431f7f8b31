"""The one training loop of the encoder build: stages 1 and 2 (:func:`train_stage`) and the Robotic-CLIP adapter
(:func:`rclip_policy.pretrain.adapter_training.train_adapter`, stage 3) all run :func:`train_loop`.

The loop calls ``step_fn(step) -> metrics`` for ``step`` in ``[start, steps)`` (``step_fn`` returns None when its
data ran out), setting every parameter group's lr to ``initial_lr * lr_factor(step)`` first (no ``lr_factor``:
the lr is left alone). It shows a tqdm bar, keeps a history row every ``log_every`` steps (also sent to the
``rclip_policy.pretrain`` logger) and saves a resumable training state every ``ckpt_every`` steps and at the end,
atomically: ``{"module", "optimizer", "step", "history", "seconds", "tag"}``.

Resuming: when the state file exists the loop continues from it; with batches drawn as a function of the step
that gives the same result as an uninterrupted run. The state's ``tag`` holds what the result depends on (the
settings and inputs); a state whose tag differs from this run's is refused with :class:`TrainingStateError`
naming what changed. ``restart=True`` (``rclip-bench encoders build --restart``) starts over instead.
"""

from __future__ import annotations

import logging
import math
import time
from contextlib import nullcontext
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, Callable

import torch
from tqdm.auto import tqdm

from rclip_policy.common.hashing import stable_json
from rclip_policy.common.io import atomic_path

__all__ = ["TrainingStateError", "LoopConfig", "LoopResult", "warmup_cosine", "tag_changes", "train_loop",
           "train_stage"]

log = logging.getLogger("rclip_policy.pretrain")

StepFn = Callable[[int], "dict[str, float] | None"]


class TrainingStateError(ValueError):
    """A saved training state made with other settings or inputs than this run's (the message names them)."""


@dataclass(frozen=True)
class LoopConfig:
    """How :func:`train_loop` runs (what it trains is the caller's ``step_fn``).

    Attributes:
        steps: optimisation steps in all (a resumed run does the rest).
        lr_factor: step -> multiplier of each parameter group's initial lr; None leaves the lr alone.
        ckpt_every: save the training state every this many steps (0: only at the end).
        log_every: keep a history row every this many steps (and at the last one).
        progress: show a tqdm bar.
        torch_seed: seed torch's RNG with ``torch_seed + start`` inside a forked RNG (the caller's RNG is left
            alone); None: torch's RNG is not touched.
    """

    steps: int
    lr_factor: Callable[[int], float] | None = None
    ckpt_every: int = 0
    log_every: int = 10
    progress: bool = True
    torch_seed: int | None = None


@dataclass
class LoopResult:
    """What a :func:`train_loop` call did.

    Attributes:
        steps: the step reached (fewer than asked when ``step_fn`` ran out of data).
        resumed_from: the step the call started at (0: a fresh start).
        seconds: training time over this call and the ones it resumed.
        history: the history rows ``{"step", <metrics rounded to 5 places>, "seconds"}``.
        metrics: the last step's metrics of this call, unrounded ({} when it trained nothing).
    """

    steps: int
    resumed_from: int
    seconds: float
    history: list[dict[str, float]]
    metrics: dict[str, float]

    @property
    def last(self) -> dict[str, float]:
        return self.history[-1] if self.history else {}


def warmup_cosine(steps: int, warmup: int, floor: float = 0.1) -> Callable[[int], float]:
    """lr factor: linear warm-up over ``warmup`` steps, then cosine decay to ``floor`` at ``steps``."""

    def factor(step: int) -> float:
        if step < warmup:
            return (step + 1) / warmup
        t = (step - warmup) / max(1, steps - warmup)
        return floor + (1 - floor) * 0.5 * (1 + math.cos(math.pi * min(1.0, t)))

    return factor


def _flat(tag: dict[str, Any], prefix: str = "") -> dict[str, str]:
    out: dict[str, str] = {}
    for key, value in tag.items():
        if isinstance(value, dict) and value:
            out.update(_flat(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = stable_json(value)
    return out


def tag_changes(saved: dict[str, Any], current: dict[str, Any]) -> list[str]:
    """``"key: saved -> current"`` for every (dotted, nested) key whose value differs; [] when equal."""
    a, b = _flat(saved), _flat(current)
    return [f"{k}: {a.get(k, '(not set)')} -> {b.get(k, '(not set)')}" for k in sorted(a.keys() | b.keys())
            if a.get(k) != b.get(k)]


def _load_state(name: str, path: Path | None, module: torch.nn.Module, opt: torch.optim.Optimizer,
                tag: dict[str, Any], restart: bool) -> tuple[int, list[dict[str, float]], float]:
    """(start step, history, seconds) from the saved state at ``path``; a state of other settings is refused."""
    if path is None or not path.is_file():
        return 0, [], 0.0
    if restart:
        log.warning("%s: starting over; the saved training state %s will be overwritten", name, path)
        return 0, [], 0.0
    state = torch.load(path, map_location="cpu", weights_only=True)
    how = (f"To resume it, rerun with the settings it was saved with; to start over, delete {path} or pass "
           "restart=True (`rclip-bench encoders build --restart`).")
    if "tag" not in state:
        raise TrainingStateError(f"{name}: the training state {path} was saved without its settings (by an older "
                                 f"version), so resuming it cannot be checked. {how}")
    changes = tag_changes(state["tag"], tag)
    if changes:
        raise TrainingStateError(f"{name}: the training state {path} was saved with other settings or inputs "
                                 f"than this run's: {'; '.join(changes)}. {how}")
    module.load_state_dict(state["module"])
    opt.load_state_dict(state["optimizer"])
    log.info("%s: resuming at step %d", name, int(state["step"]))
    return int(state["step"]), list(state["history"]), float(state["seconds"])


def train_loop(
    name: str, module: torch.nn.Module, opt: torch.optim.Optimizer, step_fn: StepFn, loop: LoopConfig, *,
    state_path: str | Path | None = None, tag: dict[str, Any] | None = None, restart: bool = False,
    on_save: Callable[[int, list[dict[str, float]]], None] | None = None,
) -> LoopResult:
    """Run ``step_fn`` from the saved state (or step 0) to ``loop.steps``; see the module docstring.

    ``module``'s state dict (its trainable part is all that changes, but saving it whole keeps this simple) and
    the optimizer's go into the state at ``state_path`` (None: nothing saved); ``on_save(step, history)`` runs
    just before each save (the adapter writes its checkpoint there).
    """
    tag = dict(tag or {})
    state_path = Path(state_path) if state_path is not None else None
    for g in opt.param_groups:
        g.setdefault("initial_lr", g["lr"])
    start, history, seconds = _load_state(name, state_path, module, opt, tag, restart)
    t0 = time.perf_counter()

    def save(step: int) -> None:
        if on_save is not None:
            on_save(step, history)
        if state_path is not None:
            with atomic_path(state_path, suffix=".pt") as tmp:
                torch.save({"module": module.state_dict(), "optimizer": opt.state_dict(), "step": step,
                            "history": history, "seconds": seconds + time.perf_counter() - t0, "tag": tag}, tmp)

    step, metrics = start, {}
    rng = torch.random.fork_rng(devices=[]) if loop.torch_seed is not None else nullcontext()
    bar = tqdm(total=loop.steps, initial=start, desc=name, unit="step", disable=not loop.progress, mininterval=2.0)
    try:
        with rng:
            if loop.torch_seed is not None:
                torch.manual_seed(loop.torch_seed + start)
            for s in range(start, loop.steps):
                if loop.lr_factor is not None:
                    factor = loop.lr_factor(s)
                    for g in opt.param_groups:
                        g["lr"] = g["initial_lr"] * factor
                out = step_fn(s)
                if out is None:  # the data ran out
                    break
                metrics, step = out, s + 1
                bar.update(1)
                bar.set_postfix(loss=f"{metrics['loss']:.4f}")
                if step % max(1, loop.log_every) == 0 or step == loop.steps:
                    history.append({"step": step, **{k: round(float(v), 5) for k, v in metrics.items()},
                                    "seconds": round(seconds + time.perf_counter() - t0, 1)})
                    log.info("%s %s", name, history[-1])
                if loop.ckpt_every and step % loop.ckpt_every == 0 and step < loop.steps:
                    save(step)
    finally:
        bar.close()
    if step > start:
        save(step)
    return LoopResult(step, start, seconds + time.perf_counter() - t0, history, metrics)


def train_stage(name: str, encoder: Any, opt: torch.optim.Optimizer, step_fn: StepFn, cfg: Any, *,
                state_path: Path | None, progress: bool, tag: dict[str, Any] | None, restart: bool = False
                ) -> dict[str, Any]:
    """Stages 1-2: :func:`train_loop` over ``encoder.model`` with the stage config's (``cfg``: steps, warmup,
    ckpt_every, log_every) warm-up + cosine schedule; the state's tag is ``{"stage", "cfg": asdict(cfg), **tag}``.
    The encoder is frozen again afterwards, whatever happens. Returns steps, resumed_from, seconds, last, history.
    """
    loop = LoopConfig(steps=cfg.steps, lr_factor=warmup_cosine(cfg.steps, cfg.warmup), ckpt_every=cfg.ckpt_every,
                      log_every=cfg.log_every, progress=progress)
    try:
        r = train_loop(name, encoder.model, opt, step_fn, loop, state_path=state_path,
                       tag={"stage": name, "cfg": asdict(cfg), **(tag or {})}, restart=restart)
    finally:
        encoder.freeze()
    return {"steps": r.steps, "resumed_from": r.resumed_from, "seconds": r.seconds, "last": r.last,
            "history": r.history}
