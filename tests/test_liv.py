"""LIV objective (hand-computed values on 2-sample, 2-d embeddings) and LIV heads over frozen features."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from rclip_policy.baselines.heads import LIVHead, LIVHeadConfig, load_head, save_head, train_liv_head
from rclip_policy.baselines.liv import (
    LIVLossConfig,
    clip_loss,
    draw_permutations,
    liv_loss,
    liv_similarity,
    vip_loss,
)

R2 = math.sqrt(2.0)




def t(rows: list[list[float]]) -> torch.Tensor:
    return torch.tensor(rows, dtype=torch.float64)


# The shared toy batch (B = 2, D = 2). With gamma = 0.5, S = cos / (1 - gamma) = 2 cos.
G = t([[1, 0], [0, 1]])  # goal frames
E0 = t([[1, 0], [1, 0]])  # o_0:    cos to G = [1, 0]        -> S = [2, 0]
ET = t([[0, 1], [1, 0]])  # o_t:    cos to G = [0, 0]        -> S = [0, 0]
ET1 = t([[1, 0], [1, 1]])  # o_t+1: cos to G = [1, 1/sqrt2]  -> S = [2, sqrt2]
EL = t([[0, 1], [1, 0]])  # instruction embeddings (a different goal)

# L_vip(G), gamma 0.5, r = -1:
#   first term  0.5 * mean(-[2, 0]) = -0.5
#   TD = r + gamma S(o_t+1) - S(o_t) = [-1 + 1 - 0, -1 + sqrt2/2 - 0] = [0, -1 + sqrt2/2]
#   second term log(1e-8 + (e^0 + e^(1 - sqrt2/2)) / 2)
VIP_G = -0.5 + math.log(1e-8 + (1.0 + math.exp(1 - R2 / 2)) / 2)
# negatives with perm [1, 0] (goals stay): shuffled o_t = [(1,0), (0,1)], o_t+1 = [(1,1), (1,0)]
#   S(o_t[p], G) = [2, 2]; S(o_t+1[p], G) = [sqrt2, 0]
#   TD = [-1 + sqrt2/2 - 2, -1 + 0 - 2] = [-3 + sqrt2/2, -3]
SWAP_EXPS = [math.exp(3 - R2 / 2), math.exp(3.0)]
IDENT_EXPS = [1.0, math.exp(1 - R2 / 2)]  # identity shuffle: the un-shuffled TD terms again
# L_vip(EL): S(o_0, EL) = [0, 2] -> -0.5; S(o_t, EL) = [2, 2]; S(o_t+1, EL) = [0, sqrt2]
#   TD = [-1 + 0 - 2, -1 + sqrt2/2 - 2] -> exps [e^3, e^(3 - sqrt2/2)]
VIP_L = -0.5 + math.log(1e-8 + (math.exp(3.0) + math.exp(3 - R2 / 2)) / 2)


def test_similarity_is_scaled_cosine() -> None:
    # cos((1,0),(1,1)) = 1/sqrt2; default gamma 0.98 -> / 0.02 = 50 / sqrt2; norms do not matter
    assert liv_similarity(t([[1, 0]]), t([[3, 3]])).item() == pytest.approx(50 / R2)
    assert liv_similarity(t([[2, 0]]), t([[5, 0]]), gamma=0.5).item() == pytest.approx(2.0)


def test_vip_loss_default_gamma_identical_states() -> None:
    # every embedding = goal: S = 50; first term 0.02 * -50 = -1; TD = -1 + 0.98*50 - 50 = -2
    # -> log(1e-8 + e^2) = 2 + 1e-8 / e^2
    x = t([[1, 0], [1, 0]])
    assert vip_loss(x, x, x, x).item() == pytest.approx(-1 + math.log(1e-8 + math.exp(2)), rel=1e-12)
    assert vip_loss(x, x, x, x).item() == pytest.approx(1.0, abs=1e-8)


def test_vip_loss_no_overflow_in_float32() -> None:
    # o_t = goal (S = 50), o_t+1 = -goal (S = -50): -TD = 1 + 0.98*50 + 50 = 100; exp(100) is inf in float32
    # loss = 0.02 * -50 + log(1e-8 + e^100) = -1 + 100
    g = torch.tensor([[1.0, 0.0]])
    loss = vip_loss(g, g, -g, g)
    assert loss.dtype == torch.float32 and loss.item() == pytest.approx(99.0, rel=1e-6)


def test_vip_loss_hand_values() -> None:
    assert vip_loss(E0, ET, ET1, G, gamma=0.5).item() == pytest.approx(VIP_G, rel=1e-12)
    assert vip_loss(E0, ET, ET1, EL, gamma=0.5).item() == pytest.approx(VIP_L, rel=1e-12)


def test_vip_negatives_fixed_permutation() -> None:
    swap, ident = torch.tensor([1, 0]), torch.tensor([0, 1])
    one = vip_loss(E0, ET, ET1, G, gamma=0.5, perms=[swap]).item()
    assert one == pytest.approx(VIP_G + math.log(1e-8 + sum(SWAP_EXPS) / 2), rel=1e-12)
    # two shuffles make ONE log-mean-exp over the concatenation (4 entries), not two terms
    two = vip_loss(E0, ET, ET1, G, gamma=0.5, perms=[swap, ident]).item()
    assert two == pytest.approx(VIP_G + math.log(1e-8 + sum(SWAP_EXPS + IDENT_EXPS) / 4), rel=1e-12)


def test_vip_negatives_from_generator_are_reproducible() -> None:
    perms = draw_permutations(2, 3, torch.Generator().manual_seed(7))
    n_swaps = sum(int(p[0] == 1) for p in perms)
    expected = VIP_G + math.log(1e-8 + (n_swaps * sum(SWAP_EXPS) + (3 - n_swaps) * sum(IDENT_EXPS)) / 6)
    got = vip_loss(E0, ET, ET1, G, gamma=0.5, num_negatives=3, generator=torch.Generator().manual_seed(7))
    assert got.item() == pytest.approx(expected, rel=1e-12)


def test_clip_loss_hand_values() -> None:
    # normalised: img = [(1,0),(0,1)], txt = [(1,0),(1,1)/sqrt2]; logits [[1, c], [0, c]], c = 1/sqrt2
    c = 1 / R2
    img_side = (math.log(1 + math.exp(c - 1)) + math.log(1 + math.exp(-c))) / 2
    txt_side = (math.log(1 + math.exp(-1)) + math.log(2)) / 2  # logits.T = [[1, 0], [c, c]]
    got = clip_loss(t([[1, 0], [0, 1]]), t([[2, 0], [1, 1]])).item()
    assert got == pytest.approx((img_side + txt_side) / 2, rel=1e-12)


def test_liv_loss_total_and_terms() -> None:
    cfg = LIVLossConfig(gamma=0.5, clip_w=1.0, vision_w=2.0, lang_w=3.0)
    terms = liv_loss(E0, ET, ET1, G, EL, cfg)
    # G vs EL: logits [[0, 1], [1, 0]]: every row's positive scores 0 against a negative at 1 -> log(1 + e)
    clip = math.log(1 + math.e)
    assert terms["clip"].item() == pytest.approx(clip, rel=1e-12)
    assert terms["vip_vision"].item() == pytest.approx(VIP_G, rel=1e-12)
    assert terms["vip_lang"].item() == pytest.approx(VIP_L, rel=1e-12)
    assert terms["total"].item() == pytest.approx(clip + 2 * VIP_G + 3 * VIP_L, rel=1e-12)
    # InfoNCE over one sample only: one class, zero loss
    assert liv_loss(E0, ET, ET1, G, EL, cfg, clip_index=torch.tensor([0]))["clip"].item() == pytest.approx(0.0)


def test_default_objective_hand_values() -> None:
    # No config: gamma 0.98 (S = 50 cos), reward -1, eps 1e-8, weights 1, no negatives.
    # vision: S(o_0, G) = [50, 0] -> 0.02 * -25 = -0.5; S(o_t, G) = [0, 0]; S(o_t+1, G) = [50, 50/sqrt2]
    #   -TD = 1 + S(o_t) - 0.98 S(o_t+1) = [-48, 1 - 49/sqrt2]: both exps are below eps, so eps sets the value
    vision = -0.5 + math.log(1e-8 + (math.exp(-48.0) + math.exp(1 - 49 / R2)) / 2)
    # lang: S(o_0, EL) = [0, 50] -> -0.5; S(o_t, EL) = [50, 50]; S(o_t+1, EL) = [0, 50/sqrt2]
    #   -TD = [51, 51 - 49/sqrt2]
    lang = -0.5 + math.log(1e-8 + (math.exp(51.0) + math.exp(51 - 49 / R2)) / 2)
    clip = math.log(1 + math.e)  # as in test_liv_loss_total_and_terms: no gamma in the InfoNCE term
    terms = liv_loss(E0, ET, ET1, G, EL)
    assert terms["vip_vision"].item() == pytest.approx(vision, rel=1e-12)
    assert terms["vip_lang"].item() == pytest.approx(lang, rel=1e-12)
    assert terms["total"].item() == pytest.approx(clip + vision + lang, rel=1e-12)
    # the constant reward enters every TD error: r = 0 scales each exp by e^-1
    r0 = liv_loss(E0, ET, ET1, G, EL, LIVLossConfig(reward=0.0))["vip_lang"].item()
    assert r0 == pytest.approx(-0.5 + math.log(1e-8 + (math.exp(50.0) + math.exp(50 - 49 / R2)) / 2), rel=1e-12)


# ---------------------------------------------------------------- heads


def _toy_features(n_ep: int = 6, length: int = 12, dim: int = 8, seed: int = 0):
    """Episodes drifting from a random start towards a per-task goal direction; text = goal direction."""
    rng = np.random.default_rng(seed)
    goals = np.eye(dim)[:2]
    img, txt = [], []
    for i in range(n_ep):
        g = goals[i % 2]
        start = rng.normal(size=dim)
        w = np.linspace(0, 1, length + 1)[:, None]
        img.append(((1 - w) * start + w * 3 * g + 0.1 * rng.normal(size=(length + 1, dim))).astype(np.float32))
        txt.append(g + 0.05 * rng.normal(size=dim))
    return img, np.asarray(txt, np.float32)


def test_identity_head_is_a_noop() -> None:
    img, txt = _toy_features()
    head, hist = train_liv_head(img, txt, LIVHeadConfig(kind="identity", steps=100), "cpu")
    assert hist == []
    x = torch.tensor(img[0])
    assert torch.allclose(head.image(x), torch.nn.functional.normalize(x, dim=-1))
    assert list(head.parameters()) == []


@pytest.mark.parametrize("kind", ["linear", "mlp"])
def test_residual_heads_start_at_identity(kind: str) -> None:
    head = LIVHead(kind, 8, hidden=16)
    x = torch.randn(5, 8, generator=torch.Generator().manual_seed(0))
    assert torch.allclose(head.image(x), torch.nn.functional.normalize(x, dim=-1))
    assert torch.allclose(head.text(x), torch.nn.functional.normalize(x, dim=-1))


def test_mlp_head_training_lowers_loss_and_is_deterministic(tmp_path) -> None:
    img, txt = _toy_features()
    cfg = LIVHeadConfig(kind="mlp", steps=150, lr=3e-3, hidden=32, log_every=10, seed=3)
    head, hist = train_liv_head(img, txt, cfg, "cpu")
    first = np.mean([h["total"] for h in hist[:3]])
    last = np.mean([h["total"] for h in hist[-3:]])
    assert last < first - 0.05
    assert hist[-1]["step"] == 150
    _, hist2 = train_liv_head(img, txt, cfg, "cpu")
    assert hist2 == hist
    # save / load round trip gives the same projection
    loaded = load_head(save_head(tmp_path / "head.pt", head), "cpu")
    x = torch.tensor(img[1])
    assert torch.equal(loaded.image(x), head.image(x)) and loaded.kind == "mlp"


def test_per_step_text_uses_goal_row() -> None:
    img, txt = _toy_features()
    # per-step text whose row T equals the per-episode text, other rows junk: same training as (N, D) text
    per_step = []
    for f, row in zip(img, txt):
        junk = np.full((len(f), len(row)), 7.0, np.float32)
        junk[-1] = row
        per_step.append(junk)
    cfg = LIVHeadConfig(kind="linear", steps=20, lr=1e-3, log_every=5)
    _, h_flat = train_liv_head(img, txt, cfg, "cpu")
    _, h_step = train_liv_head(img, per_step, cfg, "cpu")
    assert h_step == h_flat


def test_single_instruction_dedupes_clip_term() -> None:
    img, txt = _toy_features()
    same = np.repeat(txt[:1], len(img), axis=0)  # one task: the InfoNCE term has nothing to contrast
    _, hist = train_liv_head(img, same, LIVHeadConfig(kind="linear", steps=10, log_every=5), "cpu")
    assert all(h["clip"] == 0.0 for h in hist)


def test_bad_head_kind() -> None:
    with pytest.raises(ValueError, match="identity, linear, mlp"):
        LIVHead("transformer", 8)
