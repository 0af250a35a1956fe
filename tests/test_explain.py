"""Explanations on a tiny model trained on a rule where one word alone decides: the candidate is
the target exactly when its colour (a one-hot in its features) is the colour word's. A faithful
explanation must rank that word first; random ranking does not."""

import functools

import numpy as np
import pytest
import torch

from core_model import Scene, Scorer, TargetDependentUniter, make_config
from core_model.model.batching import pad_ids
from core_model.model.model import Batch
from core_model.scoring.explain import word_scores
from core_model.scoring.probes import (
    Edit,
    compare_instructions,
    curve_area,
    edited_encoding,
    edited_scene,
    occlude_candidate,
    occlude_regions,
    occlude_words,
    perturbation_curves,
    score_edits,
)

COLOURS = ("red", "green")
VERBS, DETS, OBJECTS = ("pick", "grab", "take", "get"), ("the", "that", "a"), ("block", "cup",
                                                                             "box", "ball")
COLOUR_WORD = 2        # "{verb} {det} {colour} {object}": one piece per word in this vocabulary
REGIONS = 5
FEATURE_DIM = 16


def toy_scene(rng: np.random.Generator) -> tuple[Scene, str, np.ndarray]:
    """A scene of regions of random colours (at least one of the named colour), its instruction
    and each region's label."""
    colours = rng.integers(0, len(COLOURS), REGIONS)
    named = int(colours[rng.integers(REGIONS)])
    features = rng.normal(0, 0.3, (REGIONS, FEATURE_DIM)).astype(np.float32)
    features[np.arange(REGIONS), colours] += 3.0
    x, y = rng.uniform(0, 100, REGIONS), rng.uniform(0, 80, REGIONS)
    boxes = np.stack([x, y, x + 20, y + 20], 1)
    text = (f"{VERBS[rng.integers(4)]} {DETS[rng.integers(3)]} {COLOURS[named]} "
            f"{OBJECTS[rng.integers(4)]}")
    return Scene(boxes=boxes, features=features, width=140, height=120), text, colours == named


@pytest.fixture(scope="module")
def toy_scorer(tokenizer) -> Scorer:
    """Trained for a few seconds; it must get the rule right, or nothing here means anything."""
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    model = TargetDependentUniter(make_config("tiny", head_source="target"))
    optimiser = torch.optim.Adam(model.parameters(), lr=2e-3)
    ids_of = functools.lru_cache(None)(lambda text: tokenizer.tokenize(text).ids)
    for _ in range(120):
        scenes = [toy_scene(rng) for _ in range(16)]
        ids, mask = pad_ids([ids_of(t) for _, t, _ in scenes for _ in range(REGIONS)])
        offsets = np.repeat(np.arange(16) * REGIONS, REGIONS)
        batch = Batch(input_ids=ids, text_mask=mask,
                      regions=torch.from_numpy(np.concatenate([s.features for s, _, _ in scenes])),
                      region_loc=torch.from_numpy(np.concatenate([s.locations()
                                                                  for s, _, _ in scenes])),
                      target_index=torch.from_numpy(offsets + np.tile(np.arange(REGIONS), 16)),
                      context_index=torch.from_numpy(offsets[:, None] + np.arange(REGIONS)),
                      context_mask=torch.ones(16 * REGIONS, REGIONS, dtype=torch.bool),
                      labels=torch.from_numpy(np.concatenate([y for _, _, y in scenes])).long())
        optimiser.zero_grad()
        model(batch).loss.backward()
        optimiser.step()
    return Scorer(model.eval(), tokenizer)


@pytest.fixture(scope="module")
def test_scenes() -> list[tuple[Scene, str, np.ndarray]]:
    rng = np.random.default_rng(1)
    return [toy_scene(rng) for _ in range(40)]


def test_toy_model_learned_the_rule(toy_scorer, test_scenes):
    right = [((toy_scorer.score(s, t).probs > 0.5) == y).mean() for s, t, y in test_scenes]
    assert np.mean(right) > 0.95


def test_relevance_and_occlusion_rank_the_deciding_word_first(toy_scorer, test_scenes):
    rng = np.random.default_rng(2)
    firsts = {"relevance": 0, "grad_input": 0, "occlusion": 0, "random": 0}
    for scene, text, _ in test_scenes:
        explanation = toy_scorer.explain(scene, text)
        assert [w.text for w in explanation.encoding.words][COLOUR_WORD] in COLOURS
        best = int(np.argmax(explanation.logits[:, 1] - explanation.logits[:, 0]))
        firsts["relevance"] += int(np.argmax(explanation.words(best)) == COLOUR_WORD)
        firsts["grad_input"] += int(np.argmax(explanation.words(best, "grad_input"))
                                    == COLOUR_WORD)
        occlusion = occlude_words(toy_scorer, scene, text, selected=best, candidates=[best])
        firsts["occlusion"] += int(np.argmin(occlusion.selected_delta) == COLOUR_WORD)
        firsts["random"] += int(rng.permutation(4)[0] == COLOUR_WORD)
    n = len(test_scenes)
    assert firsts["relevance"] > 0.9 * n and firsts["occlusion"] > 0.9 * n, firsts
    assert firsts["random"] < 0.5 * n, firsts


def test_batched_relevance_equals_one_candidate_at_a_time(toy_scorer, test_scenes):
    scene, text, _ = test_scenes[0]
    together = toy_scorer.explain(scene, text)
    assert together.relevance.shape == (REGIONS, together.layout.length, together.layout.length)
    assert together.labels == toy_scorer.score(scene, text).labels
    assert together.labels[together.head_token] == "[TARGET]"
    for k in range(REGIONS):
        alone = toy_scorer.explain(scene, text, candidates=[k])
        assert np.abs(alone.relevance[0] - together.relevance[k]).max() <= 1e-5
        assert np.abs(alone.grad_input[0] - together.grad_input[k]).max() <= 1e-5
    np.testing.assert_allclose(together.logits, toy_scorer.score(scene, text).logits, atol=1e-5)


def test_deleting_by_relevance_lowers_p_faster_than_random(toy_scorer, test_scenes):
    rng = np.random.default_rng(3)
    areas = []
    for scene, text, _ in test_scenes[:20]:
        explanation = toy_scorer.explain(scene, text)
        best = int(np.argmax(explanation.logits[:, 1] - explanation.logits[:, 0]))
        orders = [list(np.argsort(-explanation.words(best), kind="stable")),
                  list(rng.permutation(4))]
        curves = perturbation_curves(toy_scorer, scene, text, orders, kind="words",
                                     candidate=best, steps=4)
        assert np.allclose(curves[:, 0], curves[0, 0]) and curves[0, 0] > 0.5
        areas.append(curve_area(curves))
    relevance, random = np.mean(areas, axis=0)
    assert relevance < random - 0.1, (relevance, random)


@pytest.mark.parametrize("mode", ["mask", "drop"])
def test_word_occlusion_equals_a_fresh_score_of_the_edited_input(toy_scorer, test_scenes, mode):
    scene, text, _ = test_scenes[1]
    occlusion = occlude_words(toy_scorer, scene, text, mode=mode)
    encoding = toy_scorer.encode(text)
    assert occlusion.units == text.split() and occlusion.top == occlusion.selected
    for w in range(len(encoding.words)):
        edited = edited_encoding(encoding, [w], mode, toy_scorer.tokenizer.mask_id)
        assert len(edited) == len(encoding) - (mode == "drop")
        np.testing.assert_allclose(occlusion.probs[w], toy_scorer.score(scene, edited).probs,
                                   atol=1e-5)


def test_region_occlusion_equals_a_fresh_score_of_the_smaller_scene(toy_scorer, test_scenes):
    scene, text, _ = test_scenes[2]
    occlusion = occlude_regions(toy_scorer, scene, text)
    for r in range(REGIONS):
        fresh = toy_scorer.score(edited_scene(scene, [r]), text).probs
        assert np.isnan(occlusion.probs[r, r])
        np.testing.assert_allclose(np.delete(occlusion.probs[r], r), fresh, atol=1e-5)


def test_one_candidates_words_and_regions_in_one_call_equal_the_separate_probes(
        toy_scorer, test_scenes):
    scene, text, _ = test_scenes[4]
    result = toy_scorer.score(scene, text)
    k = int(np.argsort(result.probs)[-2])          # not the top candidate
    words, regions = occlude_candidate(toy_scorer, scene, result, k)
    for got, fresh in ((words, occlude_words(toy_scorer, scene, text, selected=k)),
                       (regions, occlude_regions(toy_scorer, scene, text, selected=k))):
        assert (got.kind, got.units, got.selected, got.top) == (fresh.kind, fresh.units, k,
                                                                 result.best)
        np.testing.assert_allclose(got.selected_delta, fresh.selected_delta, atol=1e-5)
    assert np.abs(words.selected_delta).max() > 0.1    # the colour word moves it
    assert np.isnan(regions.selected_delta[k]) and np.isnan(words.probs[:, result.best]).all()
    with pytest.raises(IndexError, match="candidate 9; the scene has 5"):
        occlude_candidate(toy_scorer, scene, result, 9)
    with pytest.raises(ValueError, match="the scores are of 5 regions; the scene has 4"):
        occlude_candidate(toy_scorer, edited_scene(scene, [0]), result, 1)


def test_compare_instructions_gives_both_rankings_and_the_change(toy_scorer, test_scenes):
    scene, text, _ = test_scenes[3]
    other = text.replace(next(c for c in COLOURS if c in text.split()), "purple")
    comparison = compare_instructions(toy_scorer, scene, text, other)
    np.testing.assert_allclose(comparison.delta,
                               toy_scorer.score(scene, other).probs
                               - toy_scorer.score(scene, text).probs, atol=1e-6)
    assert comparison.rankings()[0] == toy_scorer.score(scene, text).ranked()


def test_bad_requests_are_refused(toy_scorer, test_scenes, tiny_model, tokenizer):
    scene, text, _ = test_scenes[0]
    with pytest.raises(IndexError, match="the scene has 5"):
        toy_scorer.explain(scene, text, candidates=[7])
    with pytest.raises(ValueError, match="word mode"):
        score_edits(toy_scorer, scene, text, [Edit(words=frozenset({0}))], word_mode="blank")
    with pytest.raises(IndexError, match="the scene has 5"):
        score_edits(toy_scorer, scene, text, [Edit(regions=frozenset({9}))])
    with pytest.raises(ValueError, match="ranks every word once"):
        perturbation_curves(toy_scorer, scene, text, [[0, 1]], kind="words", candidate=0,
                            steps=2)
    with pytest.raises(ValueError, match="piece scores"):
        word_scores(toy_scorer.encode(text), np.zeros(2))
    training = Scorer(tiny_model, tokenizer)
    training.model.train()
    with pytest.raises(ValueError, match="eval mode"):
        training.explain(scene, text)


def test_a_pointers_read_counts_in_the_relevance(tokenizer):
    """With every layer's attention output cut, the target's state reads the regions only
    through the pointer: their relevance is then the pointer's share alone, and it is not 0."""
    torch.manual_seed(0)
    model = TargetDependentUniter(make_config("tiny", pointer=4, head_source="target")).eval()
    for layer in model.layers:
        torch.nn.init.zeros_(layer.attention.out.weight)
    torch.nn.init.normal_(model.pointer.out.weight, std=0.5)
    scorer = Scorer(model, tokenizer)
    scene = Scene(image=np.zeros((60, 80, 3), np.uint8),
                  boxes=np.array([[0, 0, 20, 20], [30, 10, 60, 40], [50, 30, 79, 59]], float),
                  features=np.random.default_rng(0).normal(size=(3, 16)).astype(np.float32))
    explained = scorer.explain(scene, "the cup left of the can")
    for k in range(3):
        regions = explained.regions(k)
        assert np.isfinite(regions).all() and regions.sum() > 1e-4
        assert np.abs(explained.pieces(k)[1:-1]).max() == 0   # no layer mixed the words in
