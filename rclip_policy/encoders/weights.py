"""The weights registry: where an encoder's weights come from (the counterpart of open_clip's pretrained.py).

A weight spec is one of

* ``shipped:<name>``: one of our checkpoints in ``rclip_policy/weights/`` (``SHIPPED``; made by
  ``rclip-bench encoders build``); ``shipped:<name>@<version>`` (``shipped:clip-mini@v2``): that name in one
  build for good, which stays loadable after a rebuild (:mod:`.versions`). Absent -> :class:`MissingWeightsError` saying so. They are stored
  deduplicated (fp16, each holding only what differs from its base: ``alpha-mini`` -> ``clip-mini``,
  ``robotic-mini*`` -> ``alpha-mini``; see :mod:`.checkpoint`), so a shipped name is available only when its
  whole base chain is there (:func:`shipped_chain_complete`).
* ``openclip:<arch>/<tag>``: an open_clip pretrained tag, e.g. ``openclip:ViT-B-32/openai``. Served from the local
  cache when it is there; otherwise it needs the network, and offline (``HF_HUB_OFFLINE``/``RCLIP_OFFLINE`` set, or
  a 2-second connection probe failing) it fails at once with :class:`WeightsUnavailableError`.
* ``file:<path>``: a local file: one of our checkpoints, an open_clip or OpenAI CLIP file (see :mod:`.clip`).
* ``random`` / ``random:<backbone>``: seeded random initialisation (of the encoder's backbone, or the one named).
* ``<spec>+file:<path>``: overlay an official Alpha-CLIP visual-tower checkpoint on a full model, e.g.
  ``openclip:ViT-B-16/openai+file:clip_b16_grit1m_fultune_8xe.pth`` (the text tower is the original CLIP's).

A bare shipped name (``clip-mini``) or an existing path is accepted as shorthand.
"""

from __future__ import annotations

import hashlib
import json
import os
import socket
import threading
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

import open_clip

from rclip_policy.common.hashing import file_sha256

from .errors import MissingWeightsError, UnknownNameError, WeightsUnavailableError
from .versions import split_version, versioned_path

__all__ = [
    "WEIGHTS_DIR",
    "SHIPPED",
    "ShippedWeights",
    "WeightSource",
    "parse_weights",
    "shipped_path",
    "shipped_chain_complete",
    "weights_fingerprint",
    "weights_available",
    "network_available",
    "cached_openclip_file",
    "resolve_openclip",
]

WEIGHTS_DIR = Path(__file__).resolve().parent.parent / "weights"
_BUILD_HINT = "`rclip-bench encoders build` creates it"


@dataclass(frozen=True)
class ShippedWeights:
    """A checkpoint we ship: ``WEIGHTS_DIR/<name>.safetensors`` + ``.json``."""

    name: str
    kind: str
    backbone: str
    description: str


SHIPPED: dict[str, ShippedWeights] = {
    w.name: w
    for w in (
        ShippedWeights("clip-mini", "clip", "RCLIP-Mini", "CLIP-Mini, trained offline on rendered kitchen frames"),
        ShippedWeights("alpha-mini", "alpha", "RCLIP-Mini", "Alpha-CLIP fine-tune of clip-mini (mask channel)"),
        ShippedWeights("robotic-mini", "robotic", "RCLIP-Mini", "Robotic-CLIP adapter on alpha-mini"),
        ShippedWeights("robotic-mini-notriplet", "robotic", "RCLIP-Mini",
                       "Robotic-CLIP adapter on alpha-mini, trained without the triplet loss (ablation)"),
    )
}

SCHEMES = ("shipped", "openclip", "file", "random")


@dataclass(frozen=True)
class WeightSource:
    """One parsed part of a weight spec: ``scheme`` in SCHEMES and its ``target`` ('' for bare ``random``)."""

    scheme: str
    target: str

    def __str__(self) -> str:
        return f"{self.scheme}:{self.target}" if self.target else self.scheme


def _parse_one(part: str) -> WeightSource:
    scheme, sep, target = part.partition(":")
    if sep and scheme in SCHEMES:
        return WeightSource(scheme, target)
    if part == "random":
        return WeightSource("random", "")
    if split_version(part)[0] in SHIPPED:
        return WeightSource("shipped", part)
    if Path(part).exists():
        return WeightSource("file", part)
    raise UnknownNameError(
        f"unknown weight spec {part!r}; use one of {', '.join(s + ':' for s in SCHEMES)} "
        f"(shipped weights: {', '.join(SHIPPED)})"
    )


def parse_weights(spec: str) -> list[WeightSource]:
    """``A+B+...`` -> [A, B, ...]; the first is the full model, the rest overlays (``file:`` only)."""
    parts = [_parse_one(p.strip()) for p in spec.split("+") if p.strip()]
    if not parts:
        raise UnknownNameError(f"empty weight spec {spec!r}")
    bad = [str(p) for p in parts[1:] if p.scheme != "file"]
    if bad:
        raise UnknownNameError(f"weight overlays must be file: specs, got {', '.join(bad)}")
    return parts


def shipped_path(name: str, *, must_exist: bool = True) -> Path:
    """Path of a shipped checkpoint's safetensors file; raises MissingWeightsError when it is not there.
    ``<name>@<version>`` names one build for good (:mod:`.versions`)."""
    base, version = split_version(name)
    if version is not None:
        if base not in SHIPPED:
            raise UnknownNameError(f"unknown shipped weights {base!r}; valid: {', '.join(SHIPPED)}")
        return versioned_path(base, version, WEIGHTS_DIR, must_exist=must_exist)
    if name not in SHIPPED:
        raise UnknownNameError(f"unknown shipped weights {name!r}; valid: {', '.join(SHIPPED)}")
    path = WEIGHTS_DIR / f"{name}.safetensors"
    if must_exist and not (path.is_file() and path.with_suffix(".json").is_file()):
        raise MissingWeightsError(
            f"shipped weights {name!r} are missing: {path} (+ .json) does not exist; {_BUILD_HINT}"
        )
    return path


def shipped_chain_complete(path: Path) -> bool:
    """Whether a checkpoint's files and those of every base it refers to (by file name, same folder) exist.

    Cheap (reads JSON only; sha256 checks happen when loading)."""
    for _ in range(8):
        js = path.with_suffix(".json")
        if not (path.is_file() and js.is_file()):
            return False
        try:
            base = (json.loads(js.read_text()).get("base") or {}).get("file")
        except (OSError, ValueError, AttributeError):
            return False
        if not base:
            return True
        path = path.parent / str(base)
    return False


def weights_fingerprint(spec: str | None) -> str | None:
    """A short content id of the weights a spec names, or None where the spec itself is the identity.

    ``shipped:`` checkpoints: the sha256 values recorded in the JSON sidecars of the file and its whole base chain;
    ``file:`` parts: the files' own sha256. Other parts (``random``, ``openclip:`` tags, a plug-in's own strings
    such as ``hub``) are identified by their text, and a spec with no file in it gives None. Run records hash it
    into their ids, so rebuilt or replaced weights never reuse results of the old ones.
    """
    if not spec:
        return None
    try:
        parts = parse_weights(spec)
    except UnknownNameError:  # not a weight spec of ours (a plug-in's own string): its text is its identity
        return None
    if parts[0].scheme == "shipped" and len(parts) == 1:
        return _shipped_fingerprint(parts[0].target)
    files = [Path(p.target) for p in parts if p.scheme == "file"]
    if not files or not all(f.is_file() for f in files):
        return None
    digests = [str(p) if p.scheme != "file" else _file_digest(p.target) for p in parts]
    return hashlib.sha256("|".join(digests).encode()).hexdigest()[:16]


def _file_digest(path: str) -> str:
    """``file_sha256`` memoised on (path, size, mtime): run ids are derived for every record a run writes, and a
    ViT-B checkpoint takes ~1 s to hash."""
    st = Path(path).stat()
    return _cached_sha256(str(Path(path).resolve()), st.st_size, st.st_mtime_ns)


@lru_cache(maxsize=64)
def _cached_sha256(path: str, size: int, mtime_ns: int) -> str:
    return file_sha256(path)


def _shipped_fingerprint(name: str) -> str | None:
    path, digests = shipped_path(name, must_exist=False), []
    for _ in range(8):
        try:
            meta = json.loads(path.with_suffix(".json").read_text())
        except (OSError, ValueError):
            return None
        digests.append(str(meta.get("sha256")))
        base = (meta.get("base") or {}).get("file")
        if not base:
            return hashlib.sha256("|".join(digests).encode()).hexdigest()[:16]
        path = path.parent / str(base)
    return None


def network_available(host: str = "huggingface.co", port: int = 443, timeout: float = 2.0) -> bool:
    """A bounded probe: DNS + TCP connect within ``timeout`` seconds in total (DNS itself has no timeout, so
    the probe runs in a daemon thread that we stop waiting for)."""
    result: list[bool] = []

    def probe() -> None:
        try:
            with socket.create_connection((host, port), timeout=timeout):
                result.append(True)
        except OSError:
            result.append(False)

    thread = threading.Thread(target=probe, daemon=True)
    thread.start()
    thread.join(timeout)
    return bool(result and result[0])


def _offline_env() -> bool:
    return any(os.environ.get(v, "").strip().lower() in ("1", "true", "yes", "on")
               for v in ("HF_HUB_OFFLINE", "RCLIP_OFFLINE", "TRANSFORMERS_OFFLINE"))


def _split_openclip(target: str) -> tuple[str, str, dict]:
    arch, _, tag = target.rpartition("/")
    arch = arch.replace("/", "-")
    if not arch or not tag:
        raise UnknownNameError(f"openclip weights must be 'openclip:<arch>/<tag>', got 'openclip:{target}'")
    pcfg = open_clip.get_pretrained_cfg(arch, tag)
    if not pcfg:
        tags = open_clip.list_pretrained_tags_by_model(arch)
        raise UnknownNameError(f"open_clip has no pretrained tag {tag!r} for {arch!r}; valid tags: "
                               f"{', '.join(tags) if tags else '(none: unknown architecture)'}")
    return arch, tag, pcfg


def cached_openclip_file(pcfg: dict) -> str | None:
    """The locally cached file of an open_clip pretrained config, if any (no network)."""
    if pcfg.get("file") and os.path.isfile(pcfg["file"]):
        return pcfg["file"]
    hub = pcfg.get("hf_hub", "")
    if hub:
        from huggingface_hub import try_to_load_from_cache

        model_id, filename = os.path.split(hub)
        filename = filename or "open_clip_pytorch_model.bin"
        safe = "open_clip_model.safetensors" if filename == "open_clip_pytorch_model.bin" else (
            filename[:-4] + ".safetensors" if filename.endswith((".bin", ".pth")) else None)
        for name in filter(None, (safe, filename)):
            hit = try_to_load_from_cache(model_id, name)
            if isinstance(hit, str):
                return hit
    url = pcfg.get("url", "")
    if url:
        path = os.path.join(os.path.expanduser("~/.cache/clip"), os.path.basename(url))
        if os.path.isfile(path):
            return path
    return None


def resolve_openclip(target: str) -> tuple[str, str, dict]:
    """``<arch>/<tag>`` -> (arch, local weight file, pretrained cfg), downloading only when online."""
    arch, tag, pcfg = _split_openclip(target)
    cached = cached_openclip_file(pcfg)
    if cached:
        return arch, cached, pcfg
    offline = "HF_HUB_OFFLINE / RCLIP_OFFLINE is set" if _offline_env() else (
        None if network_available() else "no network (2 s connection probe to huggingface.co failed)")
    if offline:
        raise WeightsUnavailableError(
            f"open_clip weights {arch}/{tag} are not in the local cache and cannot be downloaded: {offline}. "
            "Use shipped weights (e.g. 'shipped:clip-mini'), 'random', or a local 'file:<path>'."
        )
    from open_clip.pretrained import download_pretrained

    return arch, download_pretrained(pcfg), pcfg


def weights_available(spec: str) -> bool:
    """Whether a weight spec can be built here without the network (shipped file present, cached tag, ...)."""
    try:
        parts = parse_weights(spec)
    except UnknownNameError:
        return False
    for part in parts:
        if part.scheme == "shipped":
            if not shipped_chain_complete(shipped_path(part.target, must_exist=False)):
                return False
        if part.scheme == "file" and not Path(part.target).is_file():
            return False
        if part.scheme == "openclip":
            try:
                if cached_openclip_file(_split_openclip(part.target)[2]) is None:
                    return False
            except UnknownNameError:
                return False
    return True
