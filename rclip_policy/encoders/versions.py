"""Versioned names of the shipped builds: ``shipped:<name>@<version>``, e.g. ``shipped:clip-mini@v2``.

``shipped:clip-mini`` names whatever build ``rclip_policy/weights/`` holds now (v4; build v5 is kept beside it in
``rclip_policy/weights/v5/``, ``shipped:clip-mini@v5``); ``shipped:clip-mini@v2`` names
one build for good (``@v1``: the session-2 build of the first policy tables; ``@v2``: the build of every table
made before 2026-12-21), so a committed table made with it
stays reproducible after a rebuild. :data:`BUILDS` records each build's files by their sha256 (the ``sha256`` of
each JSON sidecar) and a commit whose ``rclip_policy/weights/`` holds them. :func:`versioned_path` finds the files, first match wins:

1. ``rclip_policy/weights/<version>/<name>.safetensors`` (an old build kept beside the current one);
2. ``rclip_policy/weights/<name>.safetensors`` when it and its whole base chain are that build's files;
3. ``<cache>/<version>/`` (``$RCLIP_WEIGHTS_CACHE``, default ``~/.cache/rclip-bench/weights``), filled from the
   git history of a checkout (``git show <commit>:rclip_policy/weights/<file>``, each file sha256-checked).

Otherwise :class:`MissingWeightsError` says which commit holds them.
"""

from __future__ import annotations

import json
import os
import subprocess
from dataclasses import dataclass
from pathlib import Path

from rclip_policy.common.hashing import file_sha256

from .errors import MissingWeightsError, UnknownNameError

__all__ = ["ShippedBuild", "BUILDS", "split_version", "build_of", "build_in", "versioned_path", "weights_cache",
           "unversioned"]


@dataclass(frozen=True)
class ShippedBuild:
    """One shipped build: its version, date, a commit holding its files, and each file's sha256; ``folder``: where
    in ``rclip_policy/weights/`` that commit holds them ("": the top level; "v5/": a build kept beside the default)."""

    version: str
    date: str
    commit: str
    sha256: dict[str, str]
    description: str
    folder: str = ""


BUILDS: dict[str, ShippedBuild] = {b.version: b for b in (
    ShippedBuild("v1", "2026-12-13", "1d71d71", {
        "clip-mini": "394694e7d78b5b5b596ba020d6aa37556cf1e2c1ef303ff8725db71164ebbc6e",
        "alpha-mini": "7481370ce28e88d8de5b0e9b8be061856378ae0fd19a54cfd97ef7d068ffc30f",
        "robotic-mini": "b6dc60d5be73730589310d1d65b4d09b07fa49556d7b2dc2f5dfc8003f677594",
        "robotic-mini-notriplet": "bb6ecae9bcda9dcf308e9690c601a3ca47140191355e1525d125c43b74aff7f5",
    }, "the session-2 build: camera jitter 1, no crops (results/kitchen-per-task*, results/kitchen/)"),
    ShippedBuild("v2", "2026-12-16", "0cfc5d4", {
        "clip-mini": "cb998d6b06815121cb6283e7c3aff0a7c8be3fc09f36024846d9ff5f228a60b1",
        "alpha-mini": "ea49d622ab121300a465cc9e2616e5994c23ab6e7503a41a8d495116607a3b38",
        "robotic-mini": "cda410d39b882a4eb2fe5b59b204945863513476e1a99f51e25c6b1ff419e175",
        "robotic-mini-notriplet": "18bb2f74f132c154fb18a2a9d7341412c127b9da430085388defdab6f9b3d2ff",
    }, "the session-7 build: camera jitter 0, object crops, 2500 stage-1 steps (results/encoders.md)"),
    ShippedBuild("v3", "2026-12-20", "f61f6cb", {
        "clip-mini": "4053461e951c5dd9eefc59fba93177a0298e382bacd7275d73e9d0a6667ff8d3",
        "alpha-mini": "5f8ae42d0c2bf4fa329bbf72b55715ed55cce6f3b5202641f7e49b66e8be4e94",
        "robotic-mini": "1ab4ea375de4d0b9bfb486a5598ca25ad6689b97e552b0f7051f6ee41622dd4a",
        "robotic-mini-notriplet": "973e30f4faff12a7a5975e1e54b3343eae2c383851f171ef050352ec2b64d78a",
    }, "the session-17 build: v2 continued with half the views augmented and distilled from v2 (results/encoders.md)"),
    ShippedBuild("v4", "2026-12-21", "a6af112", {
        "clip-mini": "4053461e951c5dd9eefc59fba93177a0298e382bacd7275d73e9d0a6667ff8d3",
        "alpha-mini": "5f8ae42d0c2bf4fa329bbf72b55715ed55cce6f3b5202641f7e49b66e8be4e94",
        "robotic-mini": "0d10f01bb3b1eb79cd95f9d6e70f3bc68b7eeecd084d1ed4b662b82948e00b0a",
        "robotic-mini-notriplet": "1e4d1e925bbc7fbae5ab47af65a624aa040bd90320932587972d696243d70710",
    }, "the session-19 build: v3 with the Robotic-CLIP adapter's text held to its unaugmented pair (consistency "
       "0.2); clip-mini and alpha-mini are v3's files (results/encoders.md)"),
    ShippedBuild("v5", "2026-12-21", "75866e2", {
        "clip-mini": "49e7947159e12e27df517a3ed2bbdfff9d81de94283209a34de2ddcf8173a064",
        "alpha-mini": "7f5560284af924daeff6952083f45b9506704f3aad57ca896aedc952ce59547f",
        "robotic-mini": "621937f65c597ce62cce371f133fb2110cbaadecfa5ee14d6519df8b6b6819cb",
        "robotic-mini-notriplet": "016bd430a01e56e2560dfa8eeb966c0adcb0a541711a72ef4adf6f37fcba517c",
    }, "the session-20 build, kept beside the default in rclip_policy/weights/v5/: a ResNet image tower from "
       "scratch and recoloured training surfaces (results/encoders.md, 'Build v5')", folder="v5/"),
)}


def split_version(target: str) -> tuple[str, str | None]:
    """``clip-mini@v2`` -> (``clip-mini``, ``v2``); ``clip-mini`` -> (``clip-mini``, None)."""
    name, sep, version = target.partition("@")
    return name, (version if sep else None)


def unversioned(spec: str | None) -> str | None:
    """``shipped:clip-mini@v2`` (or ``clip-mini@v2``) -> ``shipped:clip-mini``; any other spec unchanged.

    For run identities: the weights fingerprint says which build it is, so a run made by a versioned name gets the
    run id of the same run made when that build was the default (the committed tables' ids)."""
    if not spec or "+" in spec or (":" in spec and not spec.startswith("shipped:")):
        return spec  # overlays, other schemes (file:, openclip:, random:): as given
    name, version = split_version(spec.removeprefix("shipped:"))
    return f"shipped:{name}" if version is not None else spec


def weights_cache() -> Path:
    return Path(os.environ.get("RCLIP_WEIGHTS_CACHE", Path.home() / ".cache" / "rclip-bench" / "weights"))


def build_of(name: str, version: str) -> ShippedBuild:
    """The build ``version`` (UnknownNameError listing the versions, or the names it holds)."""
    if version not in BUILDS:
        raise UnknownNameError(f"unknown shipped build {version!r} of {name!r}; valid versions: {', '.join(BUILDS)}")
    build = BUILDS[version]
    if name not in build.sha256:
        raise UnknownNameError(f"build {version} has no {name!r}; it holds {', '.join(build.sha256)}")
    return build


def _chain_is(path: Path, build: ShippedBuild) -> bool:
    """Whether ``path``'s JSON sidecar and those of its base chain (same folder) record ``build``'s sha256 values."""
    for _ in range(8):
        try:
            meta = json.loads(path.with_suffix(".json").read_text())
        except (OSError, ValueError):
            return False
        if not path.is_file() or meta.get("sha256") != build.sha256.get(path.stem):
            return False
        base = (meta.get("base") or {}).get("file")
        if not base:
            return True
        path = path.parent / str(base)
    return False


def build_in(name: str, weights_dir: Path) -> str | None:
    """The version of the build whose ``name`` (and its base chain) ``weights_dir`` holds; None: no known build."""
    return next((v for v, b in BUILDS.items() if name in b.sha256 and
                 _chain_is(weights_dir / f"{name}.safetensors", b)), None)


def _restore_from_git(name: str, build: ShippedBuild, weights_dir: Path, dest: Path) -> bool:
    """Write ``name`` and the files it is stored on (its JSON's base chain) of ``build`` into ``dest`` from the git
    history around ``weights_dir``; True when each is there with its recorded sha256 afterwards."""
    dest.mkdir(parents=True, exist_ok=True)
    stem: str | None = name
    for _ in range(8):
        if stem is None:
            return True
        for ext in (".json", ".safetensors"):
            target = dest / f"{stem}{ext}"
            if target.is_file():
                continue
            try:
                blob = subprocess.run(["git", "-C", str(weights_dir), "show",
                                       f"{build.commit}:./{build.folder}{stem}{ext}"],
                                      capture_output=True, check=True, timeout=120).stdout
            except (OSError, subprocess.SubprocessError):
                return False
            tmp = target.with_suffix(target.suffix + ".part")
            tmp.write_bytes(blob)
            tmp.replace(target)
        if file_sha256(dest / f"{stem}.safetensors") != build.sha256.get(stem):
            (dest / f"{stem}.safetensors").unlink()
            return False
        base = (json.loads((dest / f"{stem}.json").read_text()).get("base") or {}).get("file")
        stem = Path(str(base)).stem if base else None
    return False


def versioned_path(name: str, version: str, weights_dir: Path, *, must_exist: bool = True) -> Path:
    """The safetensors file of ``name`` in build ``version`` (module docstring: where it is looked for)."""
    build = build_of(name, version)
    candidates = [weights_dir / version, weights_dir, weights_cache() / version]
    for folder in candidates:
        if _chain_is(folder / f"{name}.safetensors", build):
            return folder / f"{name}.safetensors"
    cache = candidates[-1]
    if _restore_from_git(name, build, weights_dir, cache) and _chain_is(cache / f"{name}.safetensors", build):
        return cache / f"{name}.safetensors"
    if must_exist:
        raise MissingWeightsError(
            f"shipped weights {name}@{version} ({build.description}) are not here: looked in "
            f"{', '.join(str(c) for c in candidates)}. They are in git at commit {build.commit}: from a checkout, "
            f"`git show {build.commit}:rclip_policy/weights/{build.folder}{name}.safetensors` (and its .json, and "
            f"the files it names as its base) into {weights_dir / version}")
    return cache / f"{name}.safetensors"
