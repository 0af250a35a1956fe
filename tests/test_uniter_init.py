"""--init-uniter: a state dict in ChenRocks/UNITER's layout (names and shapes as its
model/model.py and model/layer.py define them, random values) onto tdu's model."""

import torch
import torch.nn.functional as F

from core_model import make_config
from core_model.cli import main
from core_model.model.model import CONTEXT_TYPE, TEXT_TYPE, TargetDependentUniter
from core_model.training.uniter_init import apply_uniter_init

from .toydata import make_toy_dataset

H, HEADS, FFN, IMG, VOCAB = 64, 4, 128, 16, 30522


def uniter_state(layers: int = 3, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)

    def t(*shape):
        return torch.randn(*shape, generator=g) * 0.2

    def norm(name):
        return {f"{name}.weight": 1 + t(H), f"{name}.bias": t(H)}

    def linear(name, out, inp):
        return {f"{name}.weight": t(out, inp), f"{name}.bias": t(out)}

    e, i = "uniter.embeddings.", "uniter.img_embeddings."
    state = {e + "word_embeddings.weight": t(VOCAB, H), e + "position_embeddings.weight": t(512, H),
             e + "token_type_embeddings.weight": t(2, H), **norm(e + "LayerNorm"),
             **linear(i + "img_linear", H, IMG), **norm(i + "img_layer_norm"),
             **linear(i + "pos_linear", H, 7), **norm(i + "pos_layer_norm"),
             i + "mask_embedding.weight": t(2, IMG), **norm(i + "LayerNorm"),
             **linear("uniter.pooler.dense", H, H), **linear("itm_output", 2, H),
             "cls.predictions.bias": t(VOCAB)}
    for n in range(layers):
        p = f"uniter.encoder.layer.{n}."
        for name in ("query", "key", "value"):
            state.update(linear(p + "attention.self." + name, H, H))
        state.update({**linear(p + "attention.output.dense", H, H),
                      **norm(p + "attention.output.LayerNorm"),
                      **linear(p + "intermediate.dense", FFN, H), **linear(p + "output.dense", H, FFN),
                      **norm(p + "output.LayerNorm")})
    return state


def fresh_model(**overrides) -> TargetDependentUniter:
    torch.manual_seed(0)
    config = make_config("tiny", hidden_size=H, num_heads=HEADS, intermediate_size=FFN,
                         feature_dim=IMG, **overrides)
    config.word_embedding_dim = None   # BERT's word table width, as UNITER's
    return TargetDependentUniter(config).eval()


def bert_layer(state: dict[str, torch.Tensor], n: int):
    from transformers import BertConfig
    from transformers.models.bert.modeling_bert import BertLayer
    config = BertConfig(hidden_size=H, num_attention_heads=HEADS, intermediate_size=FFN,
                        hidden_act="gelu", layer_norm_eps=1e-12, hidden_dropout_prob=0.0,
                        attention_probs_dropout_prob=0.0, attn_implementation="eager")
    layer = BertLayer(config).eval()
    prefix = f"uniter.encoder.layer.{n}."
    layer.load_state_dict({k[len(prefix):]: v for k, v in state.items() if k.startswith(prefix)})
    return layer


def save(state: dict[str, torch.Tensor], folder):
    torch.save(state, folder / "uniter.pt")
    return folder / "uniter.pt"


def test_mapped_layers_compute_what_bert_layers_with_those_weights_compute(tmp_path):
    state = uniter_state()
    model = fresh_model()
    report = apply_uniter_init(model, save(state, tmp_path), layers=[2, 0])   # ours 0 <- 2, ours 1 <- 0
    assert not report.unfit
    x = torch.randn(2, 7, H)
    key_mask = torch.ones(2, 7, dtype=torch.bool)
    key_mask[1, -2:] = False
    additive = torch.zeros(2, 1, 1, 7).masked_fill(~key_mask[:, None, None], -1e9)
    with torch.no_grad():
        for ours, theirs in ((0, 2), (1, 0)):
            expected = bert_layer(state, theirs)(x, attention_mask=additive)
            expected = expected[0] if isinstance(expected, tuple) else expected
            got, _ = model.layers[ours](x, key_mask)
            torch.testing.assert_close(got, expected, atol=1e-5, rtol=1e-5)


def test_embeddings_compute_uniters_text_and_image_embeddings(tmp_path):
    state = uniter_state()
    model = fresh_model()
    apply_uniter_init(model, save(state, tmp_path))
    e, i = "uniter.embeddings.", "uniter.img_embeddings."

    def ln(x, name):
        return F.layer_norm(x, (H,), state[name + ".weight"], state[name + ".bias"], eps=1e-12)

    def lin(x, name):
        return F.linear(x, state[name + ".weight"], state[name + ".bias"])

    ids = torch.tensor([[101, 2000, 3000, 102]])
    feat, loc = torch.randn(5, IMG), torch.rand(5, 7)
    types = state[e + "token_type_embeddings.weight"]
    text = ln(state[e + "word_embeddings.weight"][ids] + state[e + "position_embeddings.weight"][:4]
              + types[0], e + "LayerNorm")
    image = ln(ln(lin(feat, i + "img_linear"), i + "img_layer_norm")
               + ln(lin(loc, i + "pos_linear"), i + "pos_layer_norm") + types[1], i + "LayerNorm")
    with torch.no_grad():
        ours_text = model.text_embedder(ids, model.token_type.weight[TEXT_TYPE])
        ours_image = model.image_embedder(model.image_embedder.project(feat, loc),
                                          model.token_type.weight[CONTEXT_TYPE])
    torch.testing.assert_close(ours_text, text, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(ours_image, image, atol=1e-5, rtol=1e-5)


def test_every_key_is_reported_and_a_wrong_shape_is_not_dropped_silently(tmp_path):
    state = uniter_state()
    state["uniter.encoder.layer.1.intermediate.dense.weight"] = torch.randn(FFN - 1, H)
    model = fresh_model()
    before = model.layers[1].ffn_in.weight.clone()
    report = apply_uniter_init(model, save(state, tmp_path))
    assert report.unfit == ["uniter.encoder.layer.1.intermediate.dense.weight [127, 64] does not "
                            "fit layers.1.ffn_in.weight [128, 64]"]
    assert torch.equal(model.layers[1].ffn_in.weight, before)   # left as initialised
    assert ("uniter.encoder.layer.0.attention.self.query.weight+uniter.encoder.layer.0."
            "attention.self.key.weight+uniter.encoder.layer.0.attention.self.value.weight "
            "[192, 64] -> layers.0.attention.qkv.weight") in report.used
    assert "uniter.embeddings.token_type_embeddings.weight[:2] [2, 64] -> token_type.weight" \
        in report.used
    for skipped in ("uniter.pooler.dense.weight [64, 64]", "itm_output.bias [2]",
                    "uniter.img_embeddings.mask_embedding.weight [2, 16]",
                    "uniter.encoder.layer.2.output.dense.weight [64, 128]"):
        assert skipped in report.skipped
    assert all(key in report.text() for key in state)


def test_tdu_train_init_uniter_writes_the_report(tmp_path, capsys):
    toy = make_toy_dataset(tmp_path / "toy", images=(4, 2, 2))
    path = tmp_path / "uniter-base.pt"
    torch.save(uniter_state(), path)
    args = ["train", "--data", str(toy), "--config", "tiny", "--set", "region_features=cnn",
            "--set", f"feature_dim={IMG}", "--set", "crop_size=16", "--set", "cnn_channels=[8,16]",
            "--set", f"hidden_size={H}", "--set", f"intermediate_size={FFN}",
            "--set", "max_text_len=16", "--steps", "2", "--batch-size", "8", "--eval-every", "2",
            "--sizes", "all", "--precision", "fp32", "--no-progress"]
    assert main([*args, "--out", str(tmp_path / "run"), "--init-uniter", str(path),
                 "--layers", "1,0"]) == 0
    err = capsys.readouterr().err
    assert "1 not fitting" in err
    assert "word_embeddings.weight [30522, 64] does not fit text_embedder.word.weight " \
           "[30522, 32]" in err                                 # tiny's factorised table
    report = (tmp_path / "run" / "uniter_init.txt").read_text()
    assert "uniter.encoder.layer.1.output.LayerNorm.bias [64] -> layers.0.ffn_norm.bias" in report
    assert main([*args, "--out", str(tmp_path / "r2"), "--init-uniter", str(tmp_path / "no.pt")]) \
        == 2
    assert "no such file" in capsys.readouterr().err
    assert main([*args, "--out", str(tmp_path / "r3"), "--layers", "0"]) == 2
