"""`tdu record`: read back with Rerun's own reader, the recording holds one `sample` step per
failure whose probabilities and boxes are `tdu eval`'s, the attention of every layer and head,
the blueprint, the suggestion and the person's label."""

import json

import numpy as np
import pytest
import torch
from rerun.chunk import RrdReader

from core_model.cli import main as tdu
from core_model.scoring.predictions import read_predictions
from core_model.training.train import train
from recordings import blueprint as bp
from recordings.labels import LabelKey, LabelStore

from .test_train import micro_config, recipe
from .toydata import make_toy_dataset


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """Tiny models on a shared 2-core machine: a second thread only waits for the first."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A micro model trained for a few steps, and its `tdu eval` predictions on the test split."""
    root = tmp_path_factory.mktemp("record")
    data = make_toy_dataset(root / "data")
    train(data, root / "run", micro_config(), recipe(steps=8), progress=False)
    ckpt = root / "run" / "best"
    assert tdu(["eval", "--checkpoint", str(ckpt), "--data", str(data), "--split", "test",
                "--size", "all"]) == 0
    return data, ckpt, read_predictions(ckpt / "predictions-test.jsonl")


def column(store, entity, component):
    table = store.reader(index=bp.TIMELINE, contents=f"/{entity}").to_arrow_table()
    return table.column(bp.TIMELINE).to_pylist(), \
        [v[0] if isinstance(v, list) and len(v) == 1 else v
         for v in table.column(f"/{entity}:{component}").to_pylist()]


def xyxy(centers, half_sizes):
    c, h = np.asarray(centers), np.asarray(half_sizes)
    return np.concatenate([c - h, c + h], axis=-1)


def test_a_failure_recording_matches_the_eval_output(run, tmp_path, capsys):
    data, ckpt, preds = run
    failures = [r for r in preds if r.outcome in ("FP", "FN")]
    assert failures, "the micro model should fail on some test samples"
    labels = tmp_path / "labels.sqlite"
    labelled = failures[0]
    with LabelStore(labels) as store:
        store.save(LabelKey.of(data, "test", labelled.id, ckpt), "IVI",
                   "the cup is hidden", suggested="OCE", client="test")
    out = tmp_path / "failures.rrd"
    assert tdu(["record", "--checkpoint", str(ckpt), "--data", str(data), "--split", "test",
                "--predictions", str(ckpt / "predictions-test.jsonl"), "--labels", str(labels),
                "--quiet", "-o", str(out)]) == 0
    printed = capsys.readouterr().out
    assert f"rerun {out}" in printed and "--bind 127.0.0.1" in printed
    assert not list(tmp_path.glob("*.part"))

    reader = RrdReader(out)
    assert len(reader.recordings()) == 1 and len(reader.blueprints()) == 1
    store = reader.stream().collect()
    steps, ids = column(store, bp.INFO, "sample_id")
    assert steps == list(range(len(failures)))
    assert ids == [r.id for r in failures]

    _, p = column(store, bp.P, "Scalars:scalars")
    assert np.allclose(p, [r.p for r in failures], atol=1e-4)
    _, scores = column(store, bp.SCORES, "BarChart:values")
    _, centers = column(store, bp.REGIONS, "Boxes2D:centers")
    _, halves = column(store, bp.REGIONS, "Boxes2D:half_sizes")
    _, cand_c = column(store, bp.CANDIDATE, "Boxes2D:centers")
    _, cand_h = column(store, bp.CANDIDATE, "Boxes2D:half_sizes")
    _, target_c = column(store, bp.TARGET, "Boxes2D:centers")
    _, target_h = column(store, bp.TARGET, "Boxes2D:half_sizes")
    _, tensors = column(store, bp.ATTENTION, "Tensor:data")
    for i, r in enumerate(failures):
        k = r.cand_idx
        assert scores[i]["buffer"][k] == pytest.approx(r.p, abs=1e-4)
        regions = xyxy(centers[i], halves[i])
        assert len(regions) == len(scores[i]["buffer"])
        assert np.allclose(regions[k], r.cand_box, atol=0.01)
        assert np.allclose(xyxy(cand_c[i], cand_h[i]), [r.cand_box], atol=1e-3)
        assert np.allclose(xyxy(target_c[i], target_h[i]), [r.target_box], atol=1e-3)
        layers, heads, words, n = tensors[i]["shape"]
        assert tensors[i]["names"] == bp.DIM_NAMES
        assert (layers, heads, n) == (2, 2, len(regions)) and words >= 3
        assert len(tensors[i]["buffer"]) == layers * heads * words * n

    _, docs = column(store, bp.SUGGESTION, "TextDocument:text")
    assert all(d.startswith("### Suggested: ") for d in docs)
    assert "### Labelled: IVI" in docs[0] and "the cup is hidden" in docs[0]
    assert "Labelled" not in "".join(docs[1:])
    _, suggested = column(store, bp.INFO, "suggested")
    assert set(suggested) <= {"ER", "AE", "OOV", "IVI", "OCE"}
    _, instructions = column(store, bp.INSTRUCTION, "TextDocument:text")
    assert all("word pieces: " in d for d in instructions)
    assert all(("| OOV word |" in d) == ("| split |" in d or "UNK" in d) for d in instructions)
    for entity in (bp.IMAGE, bp.ATTENTION_MEAN, bp.ATTENTION_ROLLOUT):
        _, blobs = column(store, entity, "EncodedImage:blob")
        assert len(blobs) == len(failures) and all(len(b) > 100 for b in blobs)


def test_a_recording_draws_evals_scene_scores_and_rescores_those_that_disagree(run, tmp_path,
                                                                              capsys):
    """`tdu eval`'s top-1 file beside the predictions holds every candidate's logits: the
    recording draws them instead of scoring each scene again, the same boxes and bars as a
    recording that scores; a file whose logits another model wrote is caught and rescored."""
    data, ckpt, preds = run
    alone = tmp_path / "alone"
    alone.mkdir()
    (alone / "p.jsonl").write_text((ckpt / "predictions-test.jsonl").read_text())
    doctored = tmp_path / "doctored.jsonl"
    lines = [json.loads(x) for x in (ckpt / "top1-test.jsonl").read_text().splitlines()]
    for line in lines:
        line["detector"]["logits"] = [[0.0, 3.0] for _ in line["detector"]["logits"]]
    doctored.write_text("".join(json.dumps(x) + "\n" for x in lines))
    common = ["record", "--checkpoint", str(ckpt), "--data", str(data), "--split", "test",
              "--quiet"]
    recorded = {}
    for name, extra in (("scored", ["--predictions", str(alone / "p.jsonl")]),
                        ("reused", ["--predictions", str(ckpt / "predictions-test.jsonl")]),
                        ("doctored", ["--predictions", str(alone / "p.jsonl"),
                                      "--scenes", str(doctored)])):
        assert tdu(common + extra + ["-o", str(tmp_path / f"{name}.rrd")]) == 0
        recorded[name] = (RrdReader(tmp_path / f"{name}.rrd").stream().collect(),
                          capsys.readouterr().err)
    scenes = {(r.image_file, r.instruction) for r in preds if r.is_failure}
    assert "scene scores" not in recorded["scored"][1]
    assert f"scene scores of {len(scenes)} (image, instruction) pairs" in recorded["reused"][1]
    assert "scene scores of 0 " in recorded["doctored"][1]
    assert "differs from the predictions" not in "".join(err for _, err in recorded.values())
    reference = recorded["scored"][0]
    for name in ("reused", "doctored"):
        store = recorded[name][0]
        for entity, component in ((bp.SCORES, "BarChart:values"),
                                  (bp.ATTENTION, "Tensor:data")):
            _, want = column(reference, entity, component)
            _, got = column(store, entity, component)
            assert len(got) == len(want) == sum(r.is_failure for r in preds)
            for a, b in zip(got, want, strict=True):
                np.testing.assert_allclose(np.asarray(a["buffer"], np.float32),
                                           np.asarray(b["buffer"], np.float32), atol=1e-3)


def test_recording_everything_computes_the_same_predictions(run, tmp_path):
    data, ckpt, preds = run
    out = tmp_path / "all.rrd"
    assert tdu(["record", "--checkpoint", str(ckpt), "--data", str(data), "--split", "test",
                "--size", "16", "--only", "all", "--quiet", "-o", str(out)]) == 0
    store = RrdReader(out).stream().collect()
    steps, ids = column(store, bp.INFO, "sample_id")
    assert len(ids) == 16 and steps == list(range(16))
    by_id = {r.id: r for r in preds}
    _, p = column(store, bp.P, "Scalars:scalars")
    assert np.allclose(p, [by_id[i].p for i in ids], atol=1e-4)
    _, outcomes = column(store, bp.INFO, "outcome")
    assert outcomes == [by_id[i].outcome for i in ids]


def test_bad_inputs_fail_clearly_and_write_nothing(run, tmp_path, capsys):
    data, ckpt, preds = run
    base = ["record", "--checkpoint", str(ckpt), "--data", str(data), "--split", "test",
            "--quiet"]
    out = tmp_path / "x.rrd"
    assert tdu(base + ["-o", str(tmp_path / "x.mp4")]) == 2
    assert "must be a .rrd" in capsys.readouterr().err
    assert tdu(base + ["--labels", str(tmp_path / "none.sqlite"), "-o", str(out)]) == 2
    assert "no label store" in capsys.readouterr().err
    other = tmp_path / "other.jsonl"
    other.write_text(json.dumps({**preds[0].to_json(), "split": "validation"}) + "\n")
    assert tdu(base + ["--predictions", str(other), "-o", str(out)]) == 2
    assert "from split 'validation'" in capsys.readouterr().err
    other.write_text(json.dumps({**preds[0].to_json(), "id": "nope-o1-i0-r1"}) + "\n")
    assert tdu(base + ["--predictions", str(other), "-o", str(out)]) == 2
    assert "nope-o1-i0-r1 is not in" in capsys.readouterr().err
    other.write_text(json.dumps({**preds[0].to_json(), "cand_idx": preds[0].cand_idx + 1}) + "\n")
    assert tdu(base + ["--predictions", str(other), "-o", str(out)]) == 2
    assert "another detector seed" in capsys.readouterr().err
    assert tdu(base + ["--jpeg-quality", "0", "-o", str(out)]) == 2
    assert "JPEG quality" in capsys.readouterr().err
    assert not out.exists() and not list(tmp_path.glob("*.part"))


def test_a_recording_that_stops_half_way_leaves_no_file(run, tmp_path):
    from core_model.scoring.scorer import Scorer
    from recordings.record import write_recording
    from recordings.source import cases, open_split

    data, ckpt, preds = run
    scorer = Scorer.from_checkpoint(ckpt)
    dataset = open_split(scorer, data, "test", size=None, progress=False)

    def two_then_fail():
        yield from cases(dataset, preds[:2])
        raise OSError("the disk went away")

    out = tmp_path / "half.rrd"
    with pytest.raises(OSError, match="disk went away"):
        write_recording(out, scorer, two_then_fail(), total=3, progress=False)
    assert list(tmp_path.iterdir()) == []


def test_each_failure_carries_its_relevance_and_occlusion_and_no_explain_leaves_them_out(
        run, tmp_path):
    from core_model.model.checkpoint import save_checkpoint
    from core_model.scoring.probes import occlude_regions, occlude_words
    from core_model.scoring.scorer import Scorer
    from recordings.markdown import md
    from recordings.source import cases, compute_predictions, open_split
    from recordings.suggest import Evidence, suggest

    data, trained, _ = run
    # the micro model's p barely moves under any edit after 8 steps: noise on its weights makes
    # every delta large enough that a wrong number shows
    loud = Scorer.from_checkpoint(trained)
    torch.manual_seed(0)
    with torch.no_grad():
        for param in loud.model.parameters():
            param.add_(torch.randn_like(param) * 0.3)
    ckpt = save_checkpoint(tmp_path / "loud", loud.model, loud.tokenizer)
    base = ["record", "--checkpoint", str(ckpt), "--data", str(data), "--split", "test",
            "--size", "all", "--quiet"]
    out = tmp_path / "explained.rrd"
    assert tdu(base + ["--explain", "-o", str(out)]) == 0
    store = RrdReader(out).stream().collect()
    _, ids = column(store, bp.INFO, "sample_id")
    scorer = Scorer.from_checkpoint(ckpt)
    dataset = open_split(scorer, data, "test", size=None, progress=False)
    by_id = {r.id: r for r in compute_predictions(scorer, dataset, ckpt)}
    failures = [by_id[i] for i in ids]
    assert len(failures) >= 5 and all(r.is_failure for r in failures)
    steps, words = column(store, bp.EXPLAIN, "words")
    assert steps == list(range(len(failures)))
    _, word_dp = column(store, bp.EXPLAIN, "word_dp")
    _, region_dp = column(store, bp.EXPLAIN, "region_dp")
    _, word_rel = column(store, bp.EXPLAIN, "word_relevance")
    _, region_rel = column(store, bp.EXPLAIN, "region_relevance")
    _, tables = column(store, bp.OCCLUSION, "TextDocument:text")
    _, suggested = column(store, bp.INFO, "suggested")
    for entity in (bp.EXPLAIN_WORDS, bp.EXPLAIN_REGIONS):
        _, blobs = column(store, entity, "EncodedImage:blob")
        assert len(blobs) == len(failures) and all(len(b) > 100 for b in blobs)

    moved = []
    for i, case in enumerate(cases(dataset, failures)):
        pred, k = case.prediction, case.prediction.cand_idx
        by_word = occlude_words(scorer, case.scene, pred.instruction, selected=k)
        by_region = occlude_regions(scorer, case.scene, pred.instruction, selected=k)
        assert words[i] == by_word.units
        assert np.allclose(word_dp[i], by_word.selected_delta, atol=1e-5)
        assert np.allclose(region_dp[i], by_region.selected_delta, atol=1e-5, equal_nan=True)
        assert np.isnan(region_dp[i][k])           # the candidate itself is never removed
        moved.append(np.abs(by_word.selected_delta).max())
        why = scorer.explain(case.scene, pred.instruction, candidates=[k])
        assert np.allclose(word_rel[i], why.words(k), atol=1e-5)
        assert np.allclose(region_rel[i], why.regions(k), atol=1e-5)
        top = int(np.argmax(np.abs(by_word.selected_delta)))
        assert tables[i].startswith(f"### Why r{k}")
        assert md(f"moves p by {by_word.selected_delta[top]:+.2f}") in tables[i].splitlines()[1]
        rows = [line for line in tables[i].splitlines() if line.startswith("| word")
                or line.startswith("| region")]
        shown = [abs(float(line.split("|")[2])) for line in rows]
        assert 1 <= len(rows) <= 8 and shown == sorted(shown, reverse=True)
        again = suggest(pred, case.scene.boxes, by_word.base, scorer.encode(pred.instruction),
                        case.gt_boxes, evidence=Evidence(by_word, by_region))
        assert suggested[i] == again[0].category

    assert np.median(moved) > 0.01

    plain = tmp_path / "plain.rrd"
    assert tdu(base + ["--no-explain", "-o", str(plain)]) == 0
    def explained(s):
        return [c for c in s.reader(index=bp.TIMELINE, contents=f"/{bp.EXPLAIN}/**")
                .to_arrow_table().column_names if c.startswith("/")]

    assert len(explained(store)) >= 8
    assert explained(RrdReader(plain).stream().collect()) == []
