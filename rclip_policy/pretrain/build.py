"""``rclip-bench encoders build``: render the pretraining data, train the three stages, ship the checkpoints.

    from rclip_policy.pretrain.build import BuildConfig, build_encoders
    result = build_encoders(BuildConfig())                      # the shipped defaults (~65 min on 2 CPU cores from nothing)
    result = build_encoders(BuildConfig(smoke=True, out=tmp))   # every stage for a few steps (< 2 min)

The options are :class:`~.config.BuildConfig`'s fields, the same as ``rclip-bench encoders build --help``.

Stages: ``clip`` trains ``clip-mini`` from random initialisation (:mod:`.stage1_clip`); ``alpha`` tunes
``alpha-mini`` from ``clip-mini`` **as shipped** (fp16-rounded, :mod:`.stage2_alpha`); ``robotic`` trains the
adapters of ``robotic-mini`` and ``robotic-mini-notriplet`` on ``alpha-mini`` as shipped (:mod:`.stage3_robotic`);
``all`` runs the three. Each stage reads its input from ``out`` and writes its output there in the deduplicated
shipped format (:mod:`rclip_policy.encoders.checkpoint`: fp16; ``alpha-mini`` stores only its visual tower and
refers to ``clip-mini`` for the frozen text tower, ``robotic-mini*`` store only the adapter and refer to
``alpha-mini``).

Resuming: training states live in ``work`` (``clip.train.pt``, ``alpha.train.pt``, ``robotic-<substitution>/
*.train.pt``; an ``exclude`` build's stage-3 states in ``exclude-<slugs>/``) and are written every few minutes;
rerunning the same command continues from them. A stage whose output in ``out`` was produced from the same inputs
and settings (its JSON's ``provenance.build_tag``, :mod:`.tags`) is skipped, so a finished build reruns in
seconds. A training state saved with other settings or inputs (e.g. after ``clip-mini`` was retrained) is
refused, naming what changed: ``restart`` (``--restart``) starts such stages over.

Gates (:mod:`.gates`; the invariance gate, :mod:`.invariance`, except in a smoke build) are measured after export, on
the checkpoints as shipped, and stored in each JSON's
``provenance.metrics`` and in ``<results>/encoders_gates.json`` with the similarity plot ``<results>/encoders_similarity.png``
(``results`` defaults to ``results/`` for the shipped build, else to ``work``).
"""

from __future__ import annotations

import json
import logging
import shutil
import time
from pathlib import Path
from typing import Any, Callable

import torch

from rclip_policy.common.errors import CheckpointError
from rclip_policy.common.io import atomic_write_text
from rclip_policy.encoders import build_encoder, load_encoder, save_encoder
from rclip_policy.encoders.checkpoint import checkpoint_paths
from rclip_policy.encoders.factory import make_encoder
from rclip_policy.encoders.weights import WEIGHTS_DIR
from rclip_policy.pretrain import gates as G
from rclip_policy.pretrain.config import SHIPPED_NAMES, STAGES, BuildConfig
from rclip_policy.pretrain.data import PretrainData, render_pretraining_data
from rclip_policy.pretrain.datasets import ClipSet, SceneSet
from rclip_policy.pretrain.shift_ranges import check_build
from rclip_policy.pretrain.provenance import (add_timing, code_at_start, data_recipe, mtime, read_timing,
                                              stage_provenance, update_json)
from rclip_policy.pretrain.stage1_clip import train_clip_stage
from rclip_policy.pretrain.stage2_alpha import train_alpha_stage
from rclip_policy.pretrain.stage3_robotic import fresh_robotic, train_robotic_stage
from rclip_policy.pretrain.tags import stage_config, stage_tag, up_to_date

__all__ = ["BuildConfig", "STAGES", "SHIPPED_NAMES", "build_encoders", "run_gates"]

log = logging.getLogger("rclip_policy.pretrain")
STORAGE_DTYPE = torch.float16


# ---------------------------------------------------------------------------------------------------- stages
def _teacher(kind: str, scfg: Any, cfg: BuildConfig) -> Any:
    """The frozen distillation teacher of a stage (``scfg.teacher``, an encoder of ``kind``), or None."""
    if not getattr(scfg, "teacher", None):
        return None
    return build_encoder(kind, weights=scfg.teacher, seed=cfg.seed, device=cfg.device)


def _take_text_tower(enc: Any, source: Any, spec: str) -> None:
    """Copy ``source``'s text tower and logit scale (every non-``visual.`` tensor) into ``enc`` (stage 1's
    ``text_init``); a CheckpointError naming the tensors when the two text towers differ."""
    own = {k: v for k, v in enc.model.state_dict().items() if not k.startswith("visual.")}
    text = {k: v for k, v in source.model.state_dict().items() if not k.startswith("visual.")}
    bad = sorted(set(own) ^ set(text)) + [k for k in set(own) & set(text) if own[k].shape != text[k].shape]
    if bad:
        raise CheckpointError(f"stage 1's text_init {spec}: its text tower does not fit the model's ({bad[:5]})")
    enc.model.load_state_dict(text, strict=False)


def _stage_clip(cfg: BuildConfig, data: PretrainData, recipe: dict, progress: bool, tag: dict) -> Path:
    scfg = stage_config("clip", cfg)
    enc = build_encoder("clip", weights=scfg.init or "random:RCLIP-Mini", seed=cfg.seed, device=cfg.device)
    if getattr(scfg, "text_init", None):
        _take_text_tower(enc, build_encoder("clip", weights=scfg.text_init, device=cfg.device), scfg.text_init)
    scenes = SceneSet.load(data.scenes)
    t0 = time.perf_counter()
    metrics = train_clip_stage(enc, scenes, scfg, state_path=cfg.work / "clip.train.pt", progress=progress, tag=tag,
                               restart=cfg.restart, teacher=_teacher("clip", scfg, cfg))
    add_timing(cfg.work, "clip_wall", time.perf_counter() - t0)
    enc.weights = f"shipped:{SHIPPED_NAMES['clip']}"
    prov = stage_provenance(cfg, "clip", scfg, recipe, tag, metrics, metrics["seconds"], None)
    return save_encoder(enc.to("cpu"), cfg.out / SHIPPED_NAMES["clip"], provenance=prov, storage_dtype=STORAGE_DTYPE)


def _stage_alpha(cfg: BuildConfig, data: PretrainData, recipe: dict, progress: bool, tag: dict) -> Path:
    scfg = stage_config("alpha", cfg)
    base_st = checkpoint_paths(cfg.out / SHIPPED_NAMES["clip"])[0]
    clip = load_encoder(base_st, device=cfg.device, kind="clip")
    enc = make_encoder("alpha", "alpha", clip.model, clip.backbone, clip.model_cfg).to(cfg.device)
    enc.provenance = {"clip": SHIPPED_NAMES["clip"]}
    scenes = SceneSet.load(data.scenes)
    t0 = time.perf_counter()
    metrics = train_alpha_stage(enc, scenes, scfg, state_path=cfg.work / "alpha.train.pt", progress=progress,
                                tag=tag, restart=cfg.restart, teacher=_teacher("alpha", scfg, cfg))
    add_timing(cfg.work, "alpha_wall", time.perf_counter() - t0)
    enc.weights = f"shipped:{SHIPPED_NAMES['alpha']}"
    prov = stage_provenance(cfg, "alpha", scfg, recipe, tag, metrics, metrics["seconds"], SHIPPED_NAMES["clip"])
    return save_encoder(enc.to("cpu"), cfg.out / SHIPPED_NAMES["alpha"], provenance=prov, base=base_st,
                        storage_dtype=STORAGE_DTYPE)


def _stage_robotic(cfg: BuildConfig, data: PretrainData, recipe: dict, progress: bool, tag: dict, name: str) -> Path:
    scfg = stage_config(name, cfg)
    mode = scfg.substitution
    base_st = checkpoint_paths(cfg.out / SHIPPED_NAMES["alpha"])[0]
    # an exclude build keeps its states apart: they would otherwise meet (and be refused by) the full build's
    work = cfg.work / f"exclude-{'-'.join(sorted(cfg.exclude))}" if cfg.exclude else cfg.work
    work_ckpt = work / f"robotic-{mode}" / SHIPPED_NAMES[name]
    enc = fresh_robotic(load_encoder(base_st, device=cfg.device, kind="alpha"), scfg, name)
    clips = ClipSet.load(data.clips, exclude=cfg.exclude)
    t0 = time.perf_counter()
    metrics = train_robotic_stage(enc, clips, scfg, checkpoint_path=work_ckpt, progress=progress, tag=tag,
                                  restart=cfg.restart)
    seconds = add_timing(cfg.work, f"{name}-{mode}_wall", time.perf_counter() - t0)
    enc.weights = f"shipped:{SHIPPED_NAMES[name]}"
    enc.provenance = {}
    prov = stage_provenance(cfg, "robotic", scfg, recipe, tag, metrics, seconds, SHIPPED_NAMES["alpha"])
    prov["exclude"] = list(cfg.exclude)
    prov["substitution"] = mode
    return save_encoder(enc.to("cpu"), cfg.out / SHIPPED_NAMES[name], provenance=prov, base=base_st,
                        storage_dtype=STORAGE_DTYPE)


_RUNNERS: dict[str, Callable[..., Path]] = {
    "clip": _stage_clip, "alpha": _stage_alpha,
    "robotic": lambda *a: _stage_robotic(*a, name="robotic"),
    "robotic-notriplet": lambda *a: _stage_robotic(*a, name="robotic-notriplet"),
}


def _run_stage(name: str, cfg: BuildConfig, data: PretrainData, recipe: dict, progress: bool) -> Path:
    """Output ``name``'s checkpoint: the one in ``out`` when it is up to date, else trained and saved."""
    tag = stage_tag(name, cfg, data)
    out = cfg.out / SHIPPED_NAMES[name]
    if up_to_date(out, tag):
        log.info("%s: %s is up to date", name, out)
        return checkpoint_paths(out)[0]
    return _RUNNERS[name](cfg, data, recipe, progress, tag)


# ------------------------------------------------------------------------------------------------------ gates
def run_gates(out: Path, data: PretrainData, stages: set[str], results: Path | None = None,
              device: str = "cpu") -> dict[str, Any]:
    """Measure the gates of the checkpoints in ``out`` (loaded as shipped) on the held-out data."""
    gates: dict[str, Any] = {}
    names = {k: checkpoint_paths(out / v)[0] for k, v in SHIPPED_NAMES.items()}
    have = {k: p for k, p in names.items() if p.is_file()}
    load = lambda k: load_encoder(have[k], device=device, name=k)  # noqa: E731
    scenes = SceneSet.load(data.heldout_scenes) if stages & {"clip", "alpha"} else None
    if "clip" in stages and "clip" in have:
        clip = load("clip")
        gates["clip_zero_shot"] = G.zero_shot_state_gate(clip, scenes)
        gates["clip_naming"] = G.alpha_naming_gate(clip, scenes)
    if "alpha" in stages and "alpha" in have:
        alpha = load("alpha")
        gates["alpha_naming"] = G.alpha_naming_gate(alpha, scenes)
        gates["alpha_zero_shot_object_mask"] = G.zero_shot_state_gate(alpha, scenes, object_masks_in=True)
        gates["alpha_zero_shot"] = G.zero_shot_state_gate(alpha, scenes)
    if "robotic" in stages and {"robotic", "alpha", "clip"} <= set(have):
        clips = ClipSet.load(data.heldout_clips)
        rob: dict[str, Any] = {}
        for k in ("clip", "alpha"):
            enc = load(k)
            rob[f"{k} (last)"] = G.robotic_gates(enc, clips, image_mode="last")
            rob[f"{k} (last-first)"] = G.robotic_gates(enc, clips, image_mode="delta")
        for k in ("robotic", "robotic-notriplet"):
            if k in have:
                rob[k] = G.robotic_gates(load(k), clips)
        gates["robotic"] = rob
        if results is not None:
            plot = {k.replace(" (last)", ""): v for k, v in rob.items() if "last-first" not in k}
            gates["similarity_plot"] = str(G.plot_similarity(plot, Path(results) / "encoders_similarity.png"))
    return gates


def _gate_summary(gates: dict[str, Any]) -> dict[str, dict[str, Any]]:
    """Per shipped name, the gate figures to store in its JSON."""
    out: dict[str, dict[str, Any]] = {}
    if "clip_zero_shot" in gates:
        z = gates["clip_zero_shot"]
        out["clip"] = {"zero_shot_state": {"per_object": z["per_object"], "mean": z["mean"], "min": z["min"],
                                           "gate": z["gate"], "n_scenes": z["n_scenes"]}}
    if "alpha_naming" in gates:
        a = gates["alpha_naming"]
        out["alpha"] = {"naming_masked": a["masked"], "naming_whole_image": a["whole"],
                        "per_object_masked": a["per_object_masked"], "n_items": a["n_items"], "gate": a["gate"]}
    for name, r in gates.get("robotic", {}).items():
        if name in ("robotic", "robotic-notriplet"):
            out[name] = {k: r[k] for k in ("choice", "object_choice", "ties", "later_closer", "spearman", "n_items",
                                           "text_span", "image_span", "text_span_ratio", "text_span_ok")}
            out[name]["by_direction"] = r["by_direction"]
    return out


def _record_gates(cfg: BuildConfig, gates: dict[str, Any], paths: dict[str, Path]) -> None:
    """Gate figures into each checkpoint's JSON and ``<results>/encoders_gates.json`` (merged with what is there)."""
    for name, summary in _gate_summary(gates).items():
        if name in paths:
            update_json(paths[name], metrics=summary)
    gates_file = cfg.results / "encoders_gates.json"
    prev = json.loads(gates_file.read_text()) if gates_file.is_file() else {}
    invariance = prev.get("invariance", {}) | gates.get("invariance", {})  # builds side by side, by key
    prev.update(gates)
    if invariance:
        prev["invariance"] = invariance
    atomic_write_text(gates_file, json.dumps(prev, indent=1, default=str))


# ------------------------------------------------------------------------------------------------------ build
def _stages_to_run(cfg: BuildConfig) -> set[str]:
    """The asked-for stage plus the earlier ones whose outputs are missing from ``out`` (an exclude build first
    copies the shipped clip-mini / alpha-mini, which do not depend on the clips)."""
    order = ["clip", "alpha", "robotic"]
    wanted = set(order) if cfg.stage == "all" else {cfg.stage}
    if cfg.exclude and cfg.stage == "all":  # the exclusion changes stage 3 only: stages 1-2 are the shipped ones
        wanted = {"robotic"}
    if cfg.exclude and cfg.out.resolve() != WEIGHTS_DIR.resolve():
        for stage in ("clip", "alpha"):
            src_st, src_js = checkpoint_paths(WEIGHTS_DIR / SHIPPED_NAMES[stage])
            dst_st, dst_js = checkpoint_paths(cfg.out / SHIPPED_NAMES[stage])
            if stage not in wanted and src_st.is_file() and src_js.is_file() and not dst_st.is_file():
                shutil.copyfile(src_st, dst_st)
                shutil.copyfile(src_js, dst_js)
    first, last = min(order.index(s) for s in wanted), max(order.index(s) for s in wanted)
    missing = [i for i in range(first) if not checkpoint_paths(cfg.out / SHIPPED_NAMES[order[i]])[0].is_file()]
    if missing:  # build from the earliest missing one on (what follows it is built on it)
        log.info("%s is missing from %s: building it first", SHIPPED_NAMES[order[missing[0]]], cfg.out)
        wanted |= set(order[missing[0]:last + 1])
    return wanted


def build_encoders(cfg: BuildConfig, progress: bool = True) -> dict[str, Any]:
    """Run the build; returns {"paths": {name: safetensors}, "gates": {...}, "seconds": {...}, "out", "work"}."""
    cfg = check_build(cfg)  # resolved; refused if it would randomise into the held-out shifts
    code_at_start()  # the checkout's commit now, before anything trains: what every stage's provenance records
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    cfg.work.mkdir(parents=True, exist_ok=True)
    cfg.out.mkdir(parents=True, exist_ok=True)
    size = "smoke" if cfg.smoke else "full"
    t0 = time.perf_counter()
    data = render_pretraining_data(cfg.data_root, size, progress=progress, workers=cfg.render_workers,
                                   camera_jitter=cfg.camera_jitter, scene=cfg.scene, texture=cfg.texture or 0.0)
    render_s = time.perf_counter() - t0
    if render_s > 5:
        add_timing(cfg.work, "render_wall", render_s)
    recipe = data_recipe(data, size)
    stages = _stages_to_run(cfg)
    names = [n for n in ("clip", "alpha") if n in stages]
    names += ["robotic", "robotic-notriplet"] if "robotic" in stages else []
    paths: dict[str, Path] = {}
    seconds: dict[str, float] = {"render": round(render_s, 1)}
    rebuilt: set[str] = set()  # the checkpoints this run wrote (an up-to-date stage leaves its file alone)
    for name in names:
        t, before = time.perf_counter(), mtime(cfg.out / SHIPPED_NAMES[name])
        paths[name] = _run_stage(name, cfg, data, recipe, progress)
        seconds[name] = round(time.perf_counter() - t, 1)
        if mtime(cfg.out / SHIPPED_NAMES[name]) != before:
            rebuilt.add(name)
    gates: dict[str, Any] = {}
    if cfg.gates:
        t = time.perf_counter()
        gates = run_gates(cfg.out, data, stages, cfg.results, cfg.device)
        if not cfg.smoke:  # the fourth gate (minutes: renders expert states of the five tasks)
            from rclip_policy.pretrain.invariance import gate_build, gate_views_config  # noqa: PLC0415

            gates["invariance"] = gate_build(cfg.out, names, device=cfg.device, log=log.info,
                                             cfg=gate_views_config(scene=cfg.scene))
        seconds["gates"] = round(time.perf_counter() - t, 1)
        _record_gates(cfg, gates, paths)
    seconds["total"] = round(time.perf_counter() - t0, 1)
    timing = read_timing(cfg.work)
    for name in rebuilt:  # a rerun that trained nothing must not rewrite the shipped files' provenance
        update_json(paths[name], build_seconds={"this_run": seconds, "cumulative_wall": timing})
    sizes = {k: p.stat().st_size for k, p in paths.items()}
    return {"paths": {k: str(v) for k, v in paths.items()}, "gates": gates, "seconds": seconds,
            "cumulative_seconds": timing, "sizes": sizes, "out": str(cfg.out), "work": str(cfg.work)}
