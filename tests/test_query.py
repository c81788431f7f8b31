"""Query extraction (rule-based tagger) and the mapping of action words to CLIP BPE token positions."""

from __future__ import annotations

import sys
import types

import pytest

from rclip_policy.encoders.base import get_tokenizer
from rclip_policy.encoders.query import action_token_positions, available_tagger, extract_query
from rclip_policy.envs.tasks import TASKS

CASES = {
    # kitchen instructions
    "open microwave": (("open",), ("microwave",)),
    "open left door": (("open",), ("left door",)),
    "slide cabinet": (("slide",), ("cabinet",)),
    "switch on light": (("switch", "on"), ("light",)),
    "turn on stove": (("turn", "on"), ("stove",)),
    "close microwave": (("close",), ("microwave",)),
    "switch off light": (("switch", "off"), ("light",)),
    "turn off stove": (("turn", "off"), ("stove",)),
    "slide cabinet closed": (("slide", "closed"), ("cabinet",)),
    # typical manipulation instructions
    "place towel to the left of the blue fork": (("place",), ("towel", "blue fork")),
    "pick up the red cup": (("pick", "up"), ("red cup",)),
    "put the spoon in the bowl": (("put",), ("spoon", "bowl")),
    "Put the spoon in the bowl.": (("put",), ("spoon", "bowl")),
    "turn the stove on": (("turn", "on"), ("stove",)),
    "pick up the red cup and put it in the bowl": (("pick", "up", "put"), ("red cup", "bowl")),
    "Pushing something from left to right": (("pushing",), ("something",)),
    "move the green block on top of the yellow box": (("move",), ("green block", "yellow box")),
}


@pytest.mark.parametrize("instruction", list(CASES))
def test_rule_based_extraction(instruction):
    q = extract_query(instruction, tagger="rules")
    assert (q.action_words, q.object_phrases) == CASES[instruction]
    assert q.tagger == "rules"


def test_every_task_instruction_has_an_action_and_object():
    for task in TASKS.values():
        q = extract_query(task.instruction, tagger="rules")
        assert q.action_words and q.object_phrases == (task.object_name,), task.slug


def test_no_verb_no_action():
    q = extract_query("microwave", tagger="rules")
    assert q.action_words == () and q.object_phrases == ("microwave",)
    assert extract_query("", tagger="rules").action_words == ()


@pytest.fixture
def fresh_tagger_detection():
    """available_tagger() caches its answer: detect afresh here, and again after the fakes are gone."""
    available_tagger.cache_clear()
    yield
    available_tagger.cache_clear()


def _fake_nltk(pos_tag) -> types.ModuleType:
    mod = types.ModuleType("nltk")
    mod.pos_tag = pos_tag
    return mod


def _no_tagger_data(words):
    raise LookupError("Resource averaged_perceptron_tagger not found")


@pytest.mark.parametrize(("nltk", "expected"), [
    (None, "rules"),  # neither spacy nor nltk importable
    (_fake_nltk(_no_tagger_data), "rules"),  # nltk without its tagger data
    (_fake_nltk(lambda words: [(w, "VB") for w in words]), "nltk"),
])
def test_tagger_detection_falls_back_in_order(fresh_tagger_detection, monkeypatch, nltk, expected):
    monkeypatch.setitem(sys.modules, "spacy", None)  # None in sys.modules: the import raises ImportError
    monkeypatch.setitem(sys.modules, "nltk", nltk)
    assert available_tagger() == expected
    assert extract_query("open microwave").tagger == expected  # "auto" uses the detected tagger


@pytest.mark.parametrize("instruction", list(CASES))
def test_word_tokens_concatenate_to_the_full_tokenisation(instruction):
    tok = get_tokenizer(32)
    q = extract_query(instruction, tagger="rules")
    pieces = [t for w in q.words for t in tok.encode(w)]
    assert [tok.sot_token_id] + pieces + [tok.eot_token_id] == tok([instruction])[0][: len(pieces) + 2].tolist()


def test_action_token_positions():
    tok = get_tokenizer(32)
    assert action_token_positions("switch on light", tok) == [1, 2]
    assert action_token_positions("turn the stove on", tok) == [1, 4]
    # "unstacking" is two BPE tokens ("un", "stacking</w>"): both are action positions
    assert len(tok.encode("unstacking")) == 2
    assert action_token_positions("unstacking cups", tok) == [1, 2]
    ids = tok(["place towel to the left of the blue fork"])[0].tolist()
    assert [ids[p] for p in action_token_positions("place towel to the left of the blue fork", tok)] == \
        tok.encode("place")


def test_truncated_positions_are_dropped():
    tok = get_tokenizer(4)  # <sot> w1 w2 <eot>
    assert action_token_positions("the cup and then pick it up", tok, 4) == []
