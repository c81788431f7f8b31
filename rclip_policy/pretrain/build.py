"""``rclip-bench encoders build``: render the pretraining data, train the three stages, ship the checkpoints.

    from rclip_policy.pretrain.build import BuildConfig, build_encoders
    result = build_encoders(BuildConfig())                      # the shipped defaults (~90 min on 2 CPU cores)
    result = build_encoders(BuildConfig(smoke=True, out=tmp))   # every stage for a few steps (< 2 min)

or ``python -m rclip_policy.pretrain.build [--stage clip|alpha|robotic|all] [--out DIR] [--smoke]``.

Stages (see :mod:`.train`): ``clip`` trains ``clip-mini`` from random initialisation; ``alpha`` tunes
``alpha-mini`` from ``clip-mini`` **as shipped** (fp16-rounded); ``robotic`` trains the adapters of
``robotic-mini`` and ``robotic-mini-notriplet`` on ``alpha-mini`` as shipped; ``all`` runs the three. Each stage
reads its input from ``out`` and writes its output there in the deduplicated shipped format
(:mod:`rclip_policy.encoders.checkpoint`: fp16; ``alpha-mini`` stores only its visual tower and refers to
``clip-mini`` for the frozen text tower, ``robotic-mini*`` store only the adapter and refer to ``alpha-mini``).

Resuming: training states live in ``work`` (``clip.train.pt``, ``alpha.train.pt``, ``robotic/*.train.pt``) and
are written every few minutes; rerunning the same command continues from them. A stage whose output in ``out`` was
produced from the same inputs and settings (its JSON's ``provenance.build_tag``) is skipped, so a finished build
reruns in seconds. A stage whose input changed (e.g. ``clip-mini`` retrained) starts over.

Gates (:mod:`.gates`) are measured after export, on the checkpoints as shipped, and stored in each JSON's
``provenance.metrics`` and in ``<results>/encoders_gates.json`` with the similarity plot ``<results>/encoders_similarity.png``
(``results`` defaults to ``results/`` for the shipped build, else to ``work``).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import logging
import os
import platform
import subprocess
import time
from dataclasses import asdict, dataclass, field, replace
from functools import partial
from pathlib import Path
from typing import Any

import torch

from rclip_policy.encoders import build_encoder, load_encoder, robotic_from_alpha, save_encoder
from rclip_policy.encoders.checkpoint import _sha256, checkpoint_paths
from rclip_policy.encoders.factory import make_encoder
from rclip_policy.encoders.train_adapter import train_state_path
from rclip_policy.encoders.weights import WEIGHTS_DIR
from rclip_policy.pretrain import gates as G
from rclip_policy.pretrain.data import SIZES, PretrainData, render_pretraining_data
from rclip_policy.pretrain.train import (
    AlphaStageConfig,
    ClipSet,
    ClipStageConfig,
    SUBSTITUTIONS,
    RoboticStageConfig,
    SceneSet,
    as_additive,
    resolve_substitution,
    substitution_supported,
    train_alpha_stage,
    train_clip_stage,
    train_robotic_stage,
)

__all__ = ["BuildConfig", "STAGES", "FULL_STAGE_CONFIGS", "SMOKE_STAGE_CONFIGS", "build_encoders", "run_gates", "load_built", "main"]

log = logging.getLogger("rclip_policy.pretrain")

STAGES = ("clip", "alpha", "robotic", "all")
SHIPPED_NAMES = {"clip": "clip-mini", "alpha": "alpha-mini", "robotic": "robotic-mini",
                 "robotic-notriplet": "robotic-mini-notriplet"}
STORAGE_DTYPE = torch.float16

# Step counts are chosen from step times measured on the 2 shared CPU cores (results/encoders.md): stage 1
# ~0.85-1.3 s/step at batch 128, stage 2 ~0.6-1.2 s/step, stage 3 ~0.16-0.35 s/step (12 pairs, per adapter) ->
# 50-85 min of training (50 min on a quiet machine) after ~14 min of rendering.
FULL_STAGE_CONFIGS: dict[str, Any] = {
    # A quarter of each batch is tight crops around one object, mostly the light switch and the stove knob (6x as
    # often as each other object): without them those two states were never learnt (results/encoders.md, Gate 1).
    # 2500 steps: at 1500 the stove knob was still being learnt (88.2% zero-shot, +3 pp per 100 steps).
    "clip": ClipStageConfig(steps=2500, batch_size=128, lr=5e-4, warmup=100, crop_share=0.25,
                            crop_weights=(1.0, 1.0, 1.0, 1.0, 6.0, 6.0, 1.0), crop_min_side=16),
    "alpha": AlphaStageConfig(steps=600, batch_size=128, lr=5e-4, rest_scale=0.1, warmup=50),
    "robotic": RoboticStageConfig(steps=1500, lr=3e-4),
}
SMOKE_STAGE_CONFIGS: dict[str, Any] = {
    "clip": ClipStageConfig(steps=3, batch_size=12, warmup=1, ckpt_every=2, log_every=1),
    "alpha": AlphaStageConfig(steps=3, batch_size=12, warmup=1, ckpt_every=2, log_every=1),
    "robotic": RoboticStageConfig(steps=3, ckpt_every=2, log_every=1),
}


@dataclass
class BuildConfig:
    """What ``rclip-bench encoders build`` does.

    Attributes:
        stage: "clip", "alpha", "robotic" or "all" (later stages read the earlier ones' outputs from ``out``).
        out: folder of the output checkpoints; None = the package's ``rclip_policy/weights`` (the shipped
            defaults), or ``<work>/smoke-weights`` for a smoke build (a smoke build never overwrites the shipped
            weights unless ``out`` names them).
        work: folder of the resumable training states and the gate results (default ``cache/build``; a smoke build
            uses ``<work>/smoke``).
        data_root: folder of the rendered pretraining data (content-keyed cache; rendered when missing).
        smoke: train every stage for a few steps on the small "smoke" data (tests, CI).
        seed: model-initialisation, batch-sampling and caption seed.
        device: torch device of the training.
        threads: torch CPU threads (None: leave the current setting).
        render_workers: processes rendering the pretraining data (2: the four datasets on both cores).
        camera_jitter: camera jitter scale of the training renders (``SceneRecipe.camera_jitter``). 0 (the shipped
            build) = the benchmark's fixed camera: under jitter 1 the light switch and the stove knob were never
            learnt (results/encoders.md, Gate 1).
        exclude: task slugs whose training clips stage 3 leaves out (zero-shot check; the held-out clips keep
            them). Such a build defaults ``out`` to ``<work>/exclude-<slugs>/weights`` (never the shipped
            weights) and reuses the shipped clip-mini / alpha-mini there (stages 1-2 do not see clips).
        gates: measure the quality gates after the build.
        results: folder of ``encoders_gates.json`` and the similarity plot (default: ``results`` for a build into the
            shipped weights, else ``work``).
        stage_configs: per-stage settings (default: FULL_STAGE_CONFIGS or SMOKE_STAGE_CONFIGS).
    """

    stage: str = "all"
    out: Path | None = None
    work: Path = Path("cache/build")
    data_root: Path = Path("cache/pretrain")
    smoke: bool = False
    seed: int = 0
    device: str = "cpu"
    threads: int | None = 2
    render_workers: int = 2
    camera_jitter: float = 0.0
    exclude: tuple[str, ...] = ()
    gates: bool = True
    results: Path | None = None
    stage_configs: dict[str, Any] | None = field(default=None, repr=False)

    def resolved(self) -> "BuildConfig":
        if self.stage not in STAGES:
            raise ValueError(f"unknown stage {self.stage!r}; valid: {', '.join(STAGES)}")
        work = Path(self.work) / "smoke" if self.smoke else Path(self.work)
        if self.out is not None:
            out = Path(self.out)
        elif self.exclude:
            out = work / f"exclude-{'-'.join(sorted(self.exclude))}" / "weights"
        else:
            out = work / "smoke-weights" if self.smoke else WEIGHTS_DIR
        configs = dict(SMOKE_STAGE_CONFIGS if self.smoke else FULL_STAGE_CONFIGS)
        configs.update(self.stage_configs or {})
        configs = {k: replace(v, seed=self.seed) for k, v in configs.items()}
        if self.results is not None:
            results = Path(self.results)
        else:  # the shipped build reports into results/; any other build into its work folder
            results = Path("results") if out.resolve() == WEIGHTS_DIR.resolve() else work
        return replace(self, out=out, work=work, data_root=Path(self.data_root), stage_configs=configs,
                       results=results)


# --------------------------------------------------------------------------------------------------- helpers
def _git_commit(root: Path | None = None, weights: Path | None = None) -> dict[str, Any]:
    """HEAD of the checkout ``root`` (default: this package's) and whether tracked files differ from it. The
    shipped weights folder ``weights`` is left out of the check: a build into it changes those files itself, and
    that alone must not mark the later stages' code as dirty."""
    root = (root or Path(__file__).resolve().parents[2]).resolve()
    weights = (weights or WEIGHTS_DIR).resolve()
    exclude = [f":(exclude){weights.relative_to(root)}"] if weights.is_relative_to(root) else []
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10)
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--", ".", *exclude],
                               cwd=root, capture_output=True, text=True, timeout=10)
        if head.returncode == 0:
            return {"commit": head.stdout.strip(), "dirty": bool(dirty.stdout.strip())}
    except (OSError, subprocess.SubprocessError):
        pass
    return {"commit": None, "dirty": None}


def _data_recipe(data: PretrainData, size: str) -> dict[str, Any]:
    out: dict[str, Any] = {"size": size, "sizes": asdict(SIZES[size])}
    for key, folder in asdict(data).items():
        folder = Path(folder)
        manifest = json.loads((folder / "manifest.json").read_text())
        out[key] = {"folder": folder.name, "recipe": manifest.get("recipe"), "num_shards": manifest.get("num_shards")}
    return out


def _environment(threads: int | None) -> dict[str, Any]:
    import open_clip

    return {"torch": torch.__version__, "open_clip": open_clip.__version__, "python": platform.python_version(),
            "threads": threads or torch.get_num_threads(), "cpus": os.cpu_count(),
            "machine": platform.machine(), "date": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")}


def _tag_json(tag: dict[str, Any]) -> str:
    return json.dumps(tag, sort_keys=True, default=str)


# Options added after the shipped build: left out of a stage's tag while at their default, so that adding an
# option does not make the shipped checkpoints look stale (their tags were written without it).
_LATER_OPTIONS = {"object_weights": None, "crop_share": 0.0, "crop_weights": None, "crop_min_side": 32}


def _cfg_tag(stage_cfg: Any) -> dict[str, Any]:
    """``asdict(stage_cfg)`` minus the later options that keep their default (see ``_LATER_OPTIONS``)."""
    return {k: v for k, v in asdict(stage_cfg).items() if not (k in _LATER_OPTIONS and v == _LATER_OPTIONS[k])}


def _up_to_date(path: Path, tag: dict[str, Any]) -> bool:
    """Whether the checkpoint at ``path`` exists, is intact and was built from ``tag``."""
    st, js = checkpoint_paths(path)
    if not (st.is_file() and js.is_file()):
        return False
    try:
        config = json.loads(js.read_text())
    except ValueError:
        return False
    prov = config.get("provenance") or {}
    return _tag_json(prov.get("build_tag", {})) == _tag_json(tag) and config.get("sha256") == _sha256(st)


def _update_json(path: Path, **provenance: Any) -> None:
    """Add fields to a checkpoint's provenance (the JSON only; the safetensors and its sha256 are untouched)."""
    _, js = checkpoint_paths(path)
    config = json.loads(js.read_text())
    config.setdefault("provenance", {}).update(provenance)
    tmp = js.with_name(js.name + ".tmp")
    tmp.write_text(json.dumps(config, indent=2, default=str) + "\n")
    os.replace(tmp, js)


def _provenance(cfg: BuildConfig, stage: str, stage_cfg: Any, data_recipe: dict[str, Any], tag: dict[str, Any],
                metrics: dict[str, Any], seconds: float, base: str | None) -> dict[str, Any]:
    return {
        "built_by": f"rclip-bench encoders build --stage {stage}" + (" --smoke" if cfg.smoke else ""),
        "stage": stage, "base": base, "seed": cfg.seed, "stage_config": asdict(stage_cfg),
        "data": data_recipe, **_git_commit(), "environment": _environment(cfg.threads),
        "train_seconds": round(seconds, 1), "train_metrics": {k: v for k, v in metrics.items() if k != "history"},
        "loss_history_tail": metrics.get("history", [])[-5:], "build_tag": tag,
    }


def _mtime(checkpoint: Path) -> int | None:
    """Modification time (ns) of a checkpoint's safetensors file, None when there is none."""
    st = checkpoint_paths(checkpoint)[0]
    return st.stat().st_mtime_ns if st.is_file() else None


def _timing(work: Path) -> dict[str, float]:
    path = work / "timing.json"
    return json.loads(path.read_text()) if path.is_file() else {}


def _add_timing(work: Path, key: str, seconds: float) -> float:
    t = _timing(work)
    t[key] = round(t.get(key, 0.0) + seconds, 1)
    work.mkdir(parents=True, exist_ok=True)
    (work / "timing.json").write_text(json.dumps(t, indent=1))
    return t[key]


# ---------------------------------------------------------------------------------------------------- stages
def _stage_clip(cfg: BuildConfig, data: PretrainData, recipe: dict, progress: bool) -> Path:
    scfg = cfg.stage_configs["clip"]
    out = cfg.out / SHIPPED_NAMES["clip"]
    tag = {"stage": "clip", "data": data.scenes.name, "backbone": "RCLIP-Mini", "cfg": _cfg_tag(scfg)}
    if _up_to_date(out, tag):
        log.info("clip: %s is up to date", out)
        return checkpoint_paths(out)[0]
    enc = build_encoder("clip", weights="random:RCLIP-Mini", seed=cfg.seed, device=cfg.device)
    scenes = SceneSet.load(data.scenes)
    t0 = time.perf_counter()
    metrics = train_clip_stage(enc, scenes, scfg, state_path=cfg.work / "clip.train.pt", progress=progress, tag=tag)
    _add_timing(cfg.work, "clip_wall", time.perf_counter() - t0)
    enc.weights = f"shipped:{SHIPPED_NAMES['clip']}"
    prov = _provenance(cfg, "clip", scfg, recipe, tag, metrics, metrics["seconds"], None)
    return save_encoder(enc.to("cpu"), out, provenance=prov, storage_dtype=STORAGE_DTYPE)


def _stage_alpha(cfg: BuildConfig, data: PretrainData, recipe: dict, progress: bool) -> Path:
    scfg = cfg.stage_configs["alpha"]
    base = cfg.out / SHIPPED_NAMES["clip"]
    out = cfg.out / SHIPPED_NAMES["alpha"]
    base_st = checkpoint_paths(base)[0]
    tag = {"stage": "alpha", "data": data.scenes.name, "base_sha256": _sha256(base_st), "cfg": asdict(scfg)}
    if _up_to_date(out, tag):
        log.info("alpha: %s is up to date", out)
        return checkpoint_paths(out)[0]
    clip = load_encoder(base_st, device=cfg.device, kind="clip")
    enc = make_encoder("alpha", "alpha", clip.model, clip.backbone, clip.model_cfg).to(cfg.device)
    enc.provenance = {"clip": SHIPPED_NAMES["clip"]}
    scenes = SceneSet.load(data.scenes)
    t0 = time.perf_counter()
    metrics = train_alpha_stage(enc, scenes, scfg, state_path=cfg.work / "alpha.train.pt", progress=progress, tag=tag)
    _add_timing(cfg.work, "alpha_wall", time.perf_counter() - t0)
    enc.weights = f"shipped:{SHIPPED_NAMES['alpha']}"
    prov = _provenance(cfg, "alpha", scfg, recipe, tag, metrics, metrics["seconds"], SHIPPED_NAMES["clip"])
    return save_encoder(enc.to("cpu"), out, provenance=prov, base=base_st, storage_dtype=STORAGE_DTYPE)


def _robotic_encoder(alpha: Any, scfg: RoboticStageConfig, name: str, mode: str, out: Path) -> Any:
    """A fresh Robotic-CLIP on ``alpha`` with the substitution mode ``mode``."""
    if substitution_supported():
        from rclip_policy.encoders.configs import AdapterConfig, default_adapter_config

        adapter = AdapterConfig(**{**default_adapter_config(alpha.backbone).to_dict(), "substitution": mode})
        return robotic_from_alpha(alpha, adapter_cfg=adapter, seed=scfg.seed, name=name)
    enc = robotic_from_alpha(alpha, seed=scfg.seed, name=name)
    if mode == "add":
        if out.resolve() == WEIGHTS_DIR.resolve():
            raise ValueError("substitution='add' needs AdapterConfig.substitution in the encoder code to be "
                             "shipped; without it, build it elsewhere (out=) as an experiment")
        as_additive(enc)
    return enc


def _stage_robotic(cfg: BuildConfig, data: PretrainData, recipe: dict, progress: bool, name: str) -> Path:
    scfg: RoboticStageConfig = cfg.stage_configs["robotic"]
    if name == "robotic-notriplet":
        scfg = replace(scfg, use_triplet=False)
    mode = resolve_substitution(scfg.substitution)
    experimental = mode == "add" and not substitution_supported()
    base_st = checkpoint_paths(cfg.out / SHIPPED_NAMES["alpha"])[0]
    out = cfg.out / SHIPPED_NAMES[name]
    tag = {"stage": name, "data": data.clips.name, "exclude": list(cfg.exclude), "base_sha256": _sha256(base_st),
           "cfg": asdict(scfg)}
    if _up_to_date(out, tag):
        log.info("%s: %s is up to date", name, out)
        return checkpoint_paths(out)[0]
    work_ckpt = cfg.work / f"robotic-{mode}" / SHIPPED_NAMES[name]
    tag_file = work_ckpt.with_name(work_ckpt.name + ".tag.json")
    if tag_file.is_file() and tag_file.read_text() != _tag_json(tag):
        log.warning("%s: inputs or settings changed; restarting its adapter training", name)
        for p in (*checkpoint_paths(work_ckpt), train_state_path(work_ckpt)):
            p.unlink(missing_ok=True)
    tag_file.parent.mkdir(parents=True, exist_ok=True)
    tag_file.write_text(_tag_json(tag))
    alpha = load_encoder(base_st, device=cfg.device, kind="alpha")
    enc = _robotic_encoder(alpha, scfg, name, mode, cfg.out)
    clips = ClipSet.load(data.clips, exclude=cfg.exclude)
    t0 = time.perf_counter()
    metrics = train_robotic_stage(enc, clips, scfg, checkpoint_path=work_ckpt, progress=progress)
    seconds = _add_timing(cfg.work, f"{name}-{mode}_wall", time.perf_counter() - t0)
    enc.weights = f"shipped:{SHIPPED_NAMES[name]}"
    enc.provenance = {}
    prov = _provenance(cfg, "robotic", scfg, recipe, tag, metrics, seconds, SHIPPED_NAMES["alpha"])
    prov["exclude"] = list(cfg.exclude)
    prov["substitution"] = mode
    if experimental:
        prov["experimental_substitution"] = "add"  # only rclip_policy.pretrain loaders honour it (see .train)
    return save_encoder(enc.to("cpu"), out, provenance=prov, base=base_st, storage_dtype=STORAGE_DTYPE)


def load_built(path: Path, device: str = "cpu", name: str | None = None) -> Any:
    """``load_encoder`` that also honours the experimental additive substitution of a work-dir build."""
    enc = load_encoder(path, device=device, name=name)
    if enc.provenance.get("experimental_substitution") == "add":
        as_additive(enc)
    return enc


# ------------------------------------------------------------------------------------------------------ gates
def run_gates(out: Path, data: PretrainData, stages: set[str], results: Path | None = None,
              device: str = "cpu") -> dict[str, Any]:
    """Measure the gates of the checkpoints in ``out`` (loaded as shipped) on the held-out data."""
    gates: dict[str, Any] = {}
    names = {k: checkpoint_paths(out / v)[0] for k, v in SHIPPED_NAMES.items()}
    have = {k: p for k, p in names.items() if p.is_file()}
    load = lambda k: load_built(have[k], device=device, name=k)  # noqa: E731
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
            out[name] = {k: r[k] for k in ("choice", "object_choice", "ties", "later_closer", "spearman", "n_items")}
            out[name]["by_direction"] = r["by_direction"]
    return out


# ------------------------------------------------------------------------------------------------------ build
def _stages_to_run(cfg: BuildConfig) -> set[str]:
    """The asked-for stage plus the earlier ones whose outputs are missing from ``out`` (an exclude build first
    copies the shipped clip-mini / alpha-mini, which do not depend on the clips)."""
    import shutil

    order = ["clip", "alpha", "robotic"]
    wanted = set(order) if cfg.stage == "all" else {cfg.stage}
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
    cfg = cfg.resolved()
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    cfg.work.mkdir(parents=True, exist_ok=True)
    cfg.out.mkdir(parents=True, exist_ok=True)
    size = "smoke" if cfg.smoke else "full"
    t0 = time.perf_counter()
    data = render_pretraining_data(cfg.data_root, size, progress=progress, workers=cfg.render_workers,
                                  camera_jitter=cfg.camera_jitter)
    render_s = time.perf_counter() - t0
    if render_s > 5:
        _add_timing(cfg.work, "render_wall", render_s)
    recipe = _data_recipe(data, size)
    stages = _stages_to_run(cfg)
    paths: dict[str, Path] = {}
    seconds: dict[str, float] = {"render": round(render_s, 1)}
    runs: list[tuple[str, Any]] = [(s, fn) for s, fn in (("clip", _stage_clip), ("alpha", _stage_alpha)) if s in stages]
    if "robotic" in stages:
        runs += [(n, partial(_stage_robotic, name=n)) for n in ("robotic", "robotic-notriplet")]
    rebuilt: set[str] = set()  # the checkpoints this run wrote (an up-to-date stage leaves its file alone)
    for name, run in runs:
        t, before = time.perf_counter(), _mtime(cfg.out / SHIPPED_NAMES[name])
        paths[name] = run(cfg, data, recipe, progress)
        seconds[name] = round(time.perf_counter() - t, 1)
        if _mtime(cfg.out / SHIPPED_NAMES[name]) != before:
            rebuilt.add(name)
    gates: dict[str, Any] = {}
    if cfg.gates:
        t = time.perf_counter()
        gates = run_gates(cfg.out, data, stages, cfg.results, cfg.device)
        seconds["gates"] = round(time.perf_counter() - t, 1)
        for name, summary in _gate_summary(gates).items():
            if name in paths:
                _update_json(paths[name], metrics=summary)
        gates_file = cfg.results / "encoders_gates.json"
        prev = json.loads(gates_file.read_text()) if gates_file.is_file() else {}
        prev.update(gates)
        gates_file.parent.mkdir(parents=True, exist_ok=True)
        gates_file.write_text(json.dumps(prev, indent=1, default=str))
    seconds["total"] = round(time.perf_counter() - t0, 1)
    timing = _timing(cfg.work)
    for name in rebuilt:  # a rerun that trained nothing must not rewrite the shipped files' provenance
        _update_json(paths[name], build_seconds={"this_run": seconds, "cumulative_wall": timing})
    sizes = {k: p.stat().st_size for k, p in paths.items()}
    return {"paths": {k: str(v) for k, v in paths.items()}, "gates": gates, "seconds": seconds,
            "cumulative_seconds": timing, "sizes": sizes, "out": str(cfg.out), "work": str(cfg.work)}


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description="Build the offline default encoders (CLIP -> Alpha -> Robotic).")
    parser.add_argument("--stage", default="all", choices=STAGES)
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--work", type=Path, default=Path("cache/build"))
    parser.add_argument("--data-root", type=Path, default=Path("cache/pretrain"))
    parser.add_argument("--smoke", action="store_true")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--exclude", nargs="*", default=())
    parser.add_argument("--results", type=Path, default=None)
    parser.add_argument("--no-gates", action="store_true")
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument("--substitution", choices=SUBSTITUTIONS, default="replace",
                        help="Robotic-CLIP prompt substitution: replace (the paper, shipped) or add (experiment)")
    args = parser.parse_args(argv)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(message)s")
    base = SMOKE_STAGE_CONFIGS if args.smoke else FULL_STAGE_CONFIGS
    stage_configs = {"robotic": replace(base["robotic"], substitution=args.substitution)}
    result = build_encoders(BuildConfig(stage=args.stage, out=args.out, work=args.work, data_root=args.data_root,
                                        smoke=args.smoke, seed=args.seed, threads=args.threads,
                                        exclude=tuple(args.exclude), gates=not args.no_gates, results=args.results,
                                        stage_configs=stage_configs),
                            progress=not args.no_progress)
    gates = result.pop("gates")
    print(json.dumps(result, indent=1))
    print(G.gates_markdown(gates))


if __name__ == "__main__":
    main()
