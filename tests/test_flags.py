"""The config dataclasses make their own flags: every setting has one, with its help."""

import argparse
from dataclasses import dataclass, fields

import pytest

from core_model.cli import experiment as cli_experiment
from core_model.cli import pretrain as cli_pretrain
from core_model.cli import train as cli_train
from core_model.cli.flags import add_flags, flag_of, from_flags
from core_model.training.experiment import ExperimentConfig
from core_model.training.pretrain import PretrainConfig
from core_model.training.setting import setting
from core_model.training.train_config import TrainConfig

# config, its command, the fields set by other flags or not at all, that command's bare args
COMMANDS = [
    (TrainConfig, cli_train, {"betas", "eps", "precision"}, ["--data", "d", "--out", "o"]),
    (PretrainConfig, cli_pretrain,
     {"betas", "eps", "weight_decay", "clip", "mask_prob", "precision", "log_every"},
     ["--data", "d", "--out", "o"]),
    (ExperimentConfig, cli_experiment,
     {"images", "pretrain_images", "sizes", "precision", "workers"}, ["table2"]),
]


def parser_of(command) -> argparse.ArgumentParser:
    p = argparse.ArgumentParser()
    command.add_arguments(p)
    return p


@pytest.mark.parametrize("config, command, flagless, _", COMMANDS,
                         ids=[c[0].__name__ for c in COMMANDS])
def test_every_setting_is_a_flag_with_its_help(config, command, flagless, _):
    options = parser_of(command)._option_string_actions
    for field in fields(config):
        assert field.metadata.get("help"), f"{config.__name__}.{field.name} has no help"
        flag = flag_of(field)
        if flag is None:
            assert field.name in flagless, f"{config.__name__}.{field.name} has no flag"
        else:
            assert options[flag].help == field.metadata["help"]
    assert {f.name for f in fields(config) if flag_of(f) is None} == flagless


@pytest.mark.parametrize("config, command, _, bare", COMMANDS,
                         ids=[c[0].__name__ for c in COMMANDS])
def test_no_flags_give_the_default_config(config, command, _, bare):
    args = parser_of(command).parse_args(bare)
    assert from_flags(config, args, precision=args.dtype) == config()


def test_a_new_train_setting_is_one_field():
    @dataclass
    class Grown(TrainConfig):
        new_knob: float = setting(0.5, "a setting added later")

    p = argparse.ArgumentParser()
    add_flags(p, Grown)
    assert p._option_string_actions["--new-knob"].help == "a setting added later"
    args = p.parse_args(["--new-knob", "2", "--sizes", "all", "--layers", "1,0",
                         "--freeze-region-encoder", "--features", "F"])
    cfg = from_flags(Grown, args)
    assert cfg.new_knob == 2.0 and cfg.sizes == {"train": None, "validation": None, "test": None}
    assert cfg.uniter_layers == [1, 0] and cfg.freeze_region_encoder and cfg.features_dir == "F"
    assert from_flags(Grown, p.parse_args([])) == Grown()


def test_a_setting_argparse_cannot_read_asks_for_a_parser():
    @dataclass
    class Odd:
        pairs: dict[str, int] = setting(help="no flag can say this", factory=dict)

    with pytest.raises(TypeError, match="parse"):
        add_flags(argparse.ArgumentParser(), Odd)
