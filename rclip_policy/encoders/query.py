"""Query extraction: split an instruction into its action (verb) and its object phrases (nouns).

Robotic-CLIP needs (1) the action words, whose token embeddings the adapter replaces, and (2) the objects, which
name what the masks cover. The paper uses a part-of-speech tagger. We use one when it is importable (spaCy with
``en_core_web_sm``, or nltk with its perceptron tagger data); neither is a dependency, so the default path is a
rule-based tagger tuned to short imperative manipulation instructions:

* **verbs**: a word from ``VERBS`` (by lemma, so "pushing"/"placed"/"opens" count) at the start of a clause
  (sentence start, or after "and", "then", "please", ","). A tagger, when present, may add verbs but the lexicon
  still decides imperatives (taggers often read "open microwave" as adjective + noun).
* **phrasal verbs**: a verb directly followed by its particle from ``PHRASAL`` ("switch on", "turn off",
  "pick up") is one action; so is a result particle closing a clause ("turn the stove on", "slide cabinet closed").
* **objects**: what remains of each clause is cut at prepositions (multi-word ones first, e.g. "to the left of")
  and conjunctions; determiners, pronouns and adverbs are dropped; each non-empty run of words is an object phrase
  (colour and side adjectives stay in it: "blue fork", "left door"); bare directions ("from left to right")
  are not objects.

Token positions: the CLIP BPE tokenizer splits a word into one or more tokens; :func:`action_token_positions`
maps the action words to their token indices (index 0 is the start-of-text token).

Downstream frame choice (documented here because it is Robotic-CLIP's query-time contract): the adapter sees two
frames of the current episode, the episode's **first** frame (t1) and the **current** frame (t2), each with its
object mask; see ``rclip_policy.envs.features``.
"""

from __future__ import annotations

import html
import re
from dataclasses import dataclass
from functools import lru_cache
from typing import Any, Sequence

__all__ = [
    "Query",
    "extract_query",
    "action_token_positions",
    "action_token_mask",
    "available_tagger",
    "VERBS",
    "PHRASAL",
]

VERBS = frozenset("""
open close shut slide push pull pick place put move turn switch flip press lift grasp grab take drop stack insert
remove wipe pour fold unfold rotate twist knock throw hang cover uncover tilt poke squeeze shake spin plug unplug
hold bring set lay position drag roll tear tip raise lower hit tap touch reach carry transfer unstack sweep scoop
stir fill empty load unload release let attach detach hook unhook flick toggle activate deactivate start stop
""".split())

PHRASAL: dict[str, frozenset[str]] = {
    verb: frozenset(particles.split())
    for verb, particles in {
        "switch": "on off", "turn": "on off over around up down", "pick": "up", "put": "down away back on",
        "take": "out off away", "lift": "up", "knock": "over down", "flip": "over on off",
        "push": "down up over away back in",
        "pull": "out up down back open", "plug": "in", "unplug": "out", "throw": "away", "set": "down up",
        "lay": "down", "open": "up", "shut": "off down", "wipe": "off down", "clean": "up", "tip": "over",
        "roll": "over", "hang": "up", "fold": "up", "move": "away back up down", "bring": "up down", "tear": "off up",
        "slide": "open closed shut", "press": "down", "let": "go",
    }.items()
}
# A particle that ends a clause completes the action: "turn the stove on", "slide cabinet closed".
RESULT_PARTICLES = frozenset("on off up down open closed shut over away back".split())
CLAUSE_BREAKS = frozenset("and then please , ; first now also".split())
DROP = frozenset("""
the a an this that these those some any its it them their his her my your our itself themselves
please slowly gently carefully quickly again also now then all way just
""".split())
PREPOSITIONS = (  # longest first; matched on whole words
    "to the left of", "to the right of", "on the left of", "on the right of", "on top of", "in front of",
    "in back of", "on to", "out of", "away from", "next to", "close to", "in between", "left of", "right of",
    "to the left", "to the right", "so that", "to", "in", "into", "on", "onto", "under", "underneath", "over",
    "behind", "beside", "besides", "near", "at", "from", "with", "of", "inside", "across", "between", "towards",
    "toward", "above", "below", "by", "through", "along", "against", "off", "and", "or", "then", ",", ";",
)
# Phrases made only of these are directions ("from left to right"), not objects.
DIRECTIONS = frozenset("left right up down forward forwards backward backwards sideways top bottom".split())
COLOURS = frozenset("red green blue yellow orange purple pink black white grey gray brown silver gold".split())
_PREP_WORDS = sorted((tuple(p.split()) for p in PREPOSITIONS), key=len, reverse=True)


@dataclass(frozen=True)
class Query:
    """The parts of an instruction.

    Attributes:
        instruction: the instruction as given.
        words: its lower-cased whitespace words, as the CLIP tokenizer sees them.
        action_words: the action's words in order ("switch", "on"); empty if no verb was found.
        action_word_indices: their indices into ``words``.
        object_phrases: noun phrases without determiners ("towel", "blue fork").
        tagger: what tagged it: "rules", "spacy" or "nltk".
    """

    instruction: str
    words: tuple[str, ...]
    action_words: tuple[str, ...]
    action_word_indices: tuple[int, ...]
    object_phrases: tuple[str, ...]
    tagger: str = "rules"

    @property
    def action(self) -> str:
        return " ".join(self.action_words)


def _core(word: str) -> str:
    """The word without surrounding punctuation ("bowl." -> "bowl"); a bare comma stays a comma."""
    core = re.sub(r"^[^\w]+|[^\w]+$", "", word)
    return core or word


def lemma(word: str) -> str:
    """A verb's dictionary form by suffix rules, if the result is in ``VERBS`` (else the word itself)."""
    if word in VERBS:
        return word
    candidates = []
    if word.endswith("ing"):
        stem = word[:-3]
        candidates += [stem, stem + "e", stem[:-1] if len(stem) > 2 and stem[-1] == stem[-2] else stem]
    if word.endswith("ed"):
        stem = word[:-2]
        candidates += [stem, word[:-1], stem[:-1] if len(stem) > 2 and stem[-1] == stem[-2] else stem]
    if word.endswith("es"):
        candidates.append(word[:-2])
    if word.endswith("s"):
        candidates.append(word[:-1])
    return next((c for c in candidates if c in VERBS), word)


@lru_cache(maxsize=1)
def available_tagger() -> str:
    """"spacy", "nltk" or "rules": the best part-of-speech tagger importable here (checked once)."""
    try:
        import spacy  # noqa: F401

        _spacy_model()
        return "spacy"
    except (ImportError, OSError):
        pass
    try:
        import nltk

        nltk.pos_tag(["open", "microwave"])
        return "nltk"
    except (ImportError, LookupError):
        return "rules"


@lru_cache(maxsize=1)
def _spacy_model() -> Any:
    import spacy

    return spacy.load("en_core_web_sm")


def _tagger_verbs(words: Sequence[str], tagger: str) -> set[int]:
    """Indices a real tagger calls verbs (empty for the rule tagger)."""
    if tagger == "spacy":
        doc = _spacy_model()(" ".join(words))
        return {i for i, tok in enumerate(doc) if tok.pos_ == "VERB" and i < len(words)}
    if tagger == "nltk":
        import nltk

        return {i for i, (_, tag) in enumerate(nltk.pos_tag(list(words))) if tag.startswith("VB")}
    return set()


def _clauses(cores: Sequence[str]) -> list[list[int]]:
    out: list[list[int]] = [[]]
    for i, w in enumerate(cores):
        if w in CLAUSE_BREAKS and out[-1]:
            out.append([])
        elif w not in CLAUSE_BREAKS:
            out[-1].append(i)
    return [c for c in out if c]


def _actions_in_clause(clause: list[int], cores: Sequence[str], tagged: set[int]) -> list[int]:
    first = clause[0]
    verb = lemma(cores[first])
    if verb not in VERBS and not (first in tagged and cores[first] not in COLOURS):
        return []
    actions = [first]
    if len(clause) > 1 and cores[clause[1]] in PHRASAL.get(verb, ()):
        actions.append(clause[1])
    last = clause[-1]
    if last not in actions and len(clause) > 2 and cores[last] in RESULT_PARTICLES:
        actions.append(last)
    return actions


def _object_phrases(indices: list[int], cores: Sequence[str]) -> list[str]:
    phrases, run, i = [], [], 0
    while i < len(indices):
        match = next((p for p in _PREP_WORDS
                      if tuple(cores[j] for j in indices[i:i + len(p)]) == p), None)
        if match:
            phrases.append(run)
            run, i = [], i + len(match)
            continue
        if cores[indices[i]] not in DROP:
            run.append(cores[indices[i]])
        i += 1
    phrases.append(run)
    return [" ".join(r) for r in phrases if r and not set(r) <= DIRECTIONS]


def extract_query(instruction: str, *, tagger: str = "auto") -> Query:
    """Split an instruction into action words and object phrases.

    Args:
        instruction: e.g. "place towel to the left of the blue fork".
        tagger: "auto" (a real POS tagger if importable, else rules), "rules", "spacy" or "nltk".
    """
    tagger = available_tagger() if tagger == "auto" else tagger
    words = tuple(" ".join(html.unescape(instruction).split()).lower().split(" ")) if instruction.strip() else ()
    cores = [_core(w) for w in words]
    tagged = _tagger_verbs(words, tagger) if words else set()
    actions: list[int] = []
    objects: list[str] = []
    for clause in _clauses(cores):
        clause_actions = _actions_in_clause(clause, cores, tagged)
        actions += clause_actions
        rest = [i for i in clause if i not in clause_actions]
        objects += [p for p in _object_phrases(rest, cores) if p not in objects]
    return Query(
        instruction=instruction,
        words=words,
        action_words=tuple(cores[i] for i in actions),
        action_word_indices=tuple(actions),
        object_phrases=tuple(objects),
        tagger=tagger,
    )


def action_token_positions(instruction: str | Query, tokenizer: Any, context_length: int | None = None) -> list[int]:
    """Token indices of the action words in ``tokenizer(instruction)`` (0 = start-of-text).

    Each word is BPE-encoded on its own; because the CLIP tokenizer never merges across whitespace, the
    concatenation equals the tokenisation of the whole text. Positions cut off by truncation (the last slot
    holds end-of-text) are dropped.
    """
    query = instruction if isinstance(instruction, Query) else extract_query(instruction)
    context_length = context_length or tokenizer.context_length
    positions, offset = [], 1  # after <start_of_text>
    for i, word in enumerate(query.words):
        n = len(tokenizer.encode(word))
        if i in query.action_word_indices:
            positions += range(offset, offset + n)
        offset += n
    return [p for p in positions if p < context_length - 1]


def action_token_mask(texts: Sequence[str], tokenizer: Any, context_length: int | None = None) -> list[list[int]]:
    """Per text, a 0/1 list over token positions marking the action tokens."""
    context_length = context_length or tokenizer.context_length
    masks = []
    for text in texts:
        row = [0] * context_length
        for p in action_token_positions(text, tokenizer, context_length):
            row[p] = 1
        masks.append(row)
    return masks
