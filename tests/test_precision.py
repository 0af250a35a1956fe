"""--dtype auto: bf16 only where the hardware multiplies it natively (the probe is mocked)."""

import argparse

import pytest
import torch

from core_model.cli.info import compute_report
from core_model.cli.train import add_arguments
from core_model.runtime import precision
from core_model.runtime.precision import CpuInfo, autocast, dtype_name, resolve_dtype

AVX2_ONLY = CpuInfo(model="AMD EPYC", torch_capability="AVX2", bf16_flags=())
WITH_AMX = CpuInfo(model="Intel Xeon", torch_capability="AVX512", bf16_flags=("amx_bf16",))


@pytest.fixture(params=[(AVX2_ONLY, torch.float32), (WITH_AMX, torch.bfloat16)],
                ids=["no-native-bf16", "amx"])
def cpu(request, monkeypatch):
    info, expected = request.param
    monkeypatch.setattr(precision, "cpu_info", lambda: info)
    return expected


def test_auto_follows_the_probe_and_explicit_choices_do_not(cpu):
    assert resolve_dtype("auto") == cpu
    assert autocast("auto").fast_dtype == torch.bfloat16
    assert autocast("auto")._enabled == (cpu == torch.bfloat16)
    assert resolve_dtype("float32") == torch.float32 and resolve_dtype("bfloat16") == torch.bfloat16


def test_tdu_info_says_what_auto_picks(cpu):
    report = compute_report()
    assert f"--dtype auto on cpu: {str(cpu).removeprefix('torch.')}" in report
    assert "cores available" in report and "load average" in report
    assert ("native bf16 yes" if cpu == torch.bfloat16 else "native bf16 no") in report


def test_a_capability_torch_names_counts_without_cpuinfo_flags(monkeypatch):
    monkeypatch.setattr(precision, "cpu_info", lambda: CpuInfo("?", "AMX", ()))
    assert resolve_dtype("auto") == torch.bfloat16


def test_older_spellings_still_read_and_a_typo_is_one_line():
    assert dtype_name("bf16") == "bfloat16" and dtype_name("fp32") == "float32"
    p = argparse.ArgumentParser()
    add_arguments(p)
    base = ["--data", "d", "--out", "o"]
    assert p.parse_args(base).dtype == "auto"
    assert p.parse_args([*base, "--precision", "fp32"]).dtype == "float32"
    with pytest.raises(argparse.ArgumentTypeError, match="auto, float32, bfloat16"):
        dtype_name("half")
