"""``--precision auto|bf16|fp32`` (gato.utils.precision): the decision on faked CPU flags, forcing, bad values,
and the configs that default to ``auto``."""

from __future__ import annotations

import pytest

from gato.utils.precision import PRECISIONS, cpu_bf16_flags, precision_line, read_cpu_info, resolve_precision

AMX = ("Intel(R) Xeon(R) Platinum 8481C", frozenset({"fpu", "avx2", "avx512f", "amx_bf16", "amx_tile", "amx_int8"}))
AVX512_BF16 = ("AMD EPYC 9B14", frozenset({"fpu", "avx2", "avx512f", "avx512_bf16"}))
AVX2 = ("AMD EPYC", frozenset({"fpu", "sse4_2", "avx", "avx2", "fma"}))


@pytest.mark.parametrize(
    "cpu, want, said",
    [
        (AMX, "bf16", "has AMX (amx_bf16)"),
        (AVX512_BF16, "bf16", "has AVX512-BF16 (avx512_bf16)"),
        (AVX2, "fp32", "CPU 'AMD EPYC' has no AMX or AVX512-BF16"),
        (("Mystery CPU", frozenset()), "fp32", "no CPU flags readable"),
    ],
)
def test_auto_on_cpu_follows_the_native_bf16_flags(cpu, want, said):
    precision, why = resolve_precision("auto", "cpu", cpu_info=cpu)
    assert precision == want and why.startswith("auto: ") and said in why
    assert resolve_precision("auto", "cpu", cpu_info=lambda: cpu) == (precision, why)  # a flag source function


def test_both_native_flags_are_named():
    both = ("Xeon", frozenset({"amx_bf16", "avx512_bf16"}))
    assert resolve_precision("auto", "cpu", cpu_info=both) == (
        "bf16",
        "auto: CPU 'Xeon' has AMX (amx_bf16) and AVX512-BF16 (avx512_bf16)",
    )
    assert cpu_bf16_flags(["avx2", "avx512_bf16", "amx_bf16"]) == ["amx_bf16", "avx512_bf16"]


@pytest.mark.parametrize("cpu", [AMX, AVX2])
def test_bf16_and_fp32_force_one_whatever_the_cpu(cpu):
    assert resolve_precision("fp32", "cpu", cpu_info=cpu) == ("fp32", "forced by --precision fp32")
    precision, why = resolve_precision("bf16", "cpu", cpu_info=cpu)
    assert precision == "bf16" and why.startswith("forced by --precision bf16")
    assert ("emulated" in why) == (cpu is AVX2)  # forcing bf16 where it is slow says so


def test_auto_on_cuda_asks_torch(monkeypatch):
    import torch

    monkeypatch.setattr(torch.cuda, "is_available", lambda: True)
    monkeypatch.setattr(torch.cuda, "get_device_name", lambda index=None: "NVIDIA H100")
    monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda including_emulation=True: True)
    assert resolve_precision("auto", "cuda") == ("bf16", "auto: CUDA device 'NVIDIA H100' supports bf16")
    assert resolve_precision("auto", torch.device("cuda", 0))[0] == "bf16"
    monkeypatch.setattr(torch.cuda, "is_bf16_supported", lambda including_emulation=True: including_emulation)
    assert resolve_precision("auto", "cuda:0") == ("fp32", "auto: CUDA device 'NVIDIA H100' does not support bf16")


def test_auto_device_is_cuda_when_available_else_cpu(monkeypatch):
    import torch

    monkeypatch.setattr(torch.cuda, "is_available", lambda: False)
    assert resolve_precision("auto", "auto", cpu_info=AMX) == resolve_precision("auto", "cpu", cpu_info=AMX)
    assert resolve_precision("auto", None, cpu_info=AVX2)[0] == "fp32"


@pytest.mark.parametrize("bad", ["fp16", "BF16", "", "float32"])
def test_a_bad_value_names_the_flag_and_the_allowed_values(bad):
    with pytest.raises(ValueError, match=rf"--precision {bad!r}: must be 'auto', 'bf16' or 'fp32'"):
        resolve_precision(bad, "cpu", cpu_info=AVX2)
    with pytest.raises(ValueError, match="^--train-precision"):
        resolve_precision(bad, "cpu", flag="--train-precision", cpu_info=AVX2)


def test_cpuinfo_is_read_from_the_first_processor(tmp_path):
    f = tmp_path / "cpuinfo"
    f.write_text(
        "processor\t: 0\nvendor_id\t: AuthenticAMD\nmodel name\t: AMD EPYC\nflags\t\t: fpu avx2 fma\n\n"
        "processor\t: 1\nmodel name\t: AMD EPYC\nflags\t\t: fpu avx2 fma amx_bf16\n"
    )
    assert read_cpu_info(f) == ("AMD EPYC", frozenset({"fpu", "avx2", "fma"}))
    model, flags = read_cpu_info(tmp_path / "missing")  # not Linux: a name, no flags, so auto picks fp32
    assert model and flags == frozenset()


def test_the_first_line_format():
    assert precision_line("fp32", "auto: CPU 'AMD EPYC' has no AMX or AVX512-BF16") == (
        "precision: fp32 (auto: CPU 'AMD EPYC' has no AMX or AVX512-BF16)"
    )


def test_train_and_eval_configs_default_to_auto_and_validate_it():
    from gato.evaluate.suite import SuiteConfig
    from gato.train.config import TrainConfig

    assert PRECISIONS == ("auto", "bf16", "fp32")
    assert TrainConfig(out="o").precision == "auto"
    suite = SuiteConfig(checkpoint="c", tasks=["t"], episodes=1, out="o")
    assert suite.precision == "auto"
    for value in PRECISIONS:
        TrainConfig(out="o", precision=value).validate()
        SuiteConfig(checkpoint="c", tasks=["t"], episodes=1, out="o", precision=value).validate()
    with pytest.raises(ValueError, match="--precision 'fp16': must be 'auto', 'bf16' or 'fp32'"):
        TrainConfig(out="o", precision="fp16").validate()
    with pytest.raises(ValueError, match="--precision 'fp16': must be 'auto', 'bf16' or 'fp32'"):
        SuiteConfig(checkpoint="c", tasks=["t"], episodes=1, out="o", precision="fp16").validate()


def test_every_command_defaults_to_auto():
    from gato.cli import build_parser
    from gato.demo.pipeline import DemoConfig
    from gato.finetune.runner import FinetuneConfig
    from gato.finetune.scaling import ScalingConfig

    parser = build_parser()
    for argv in (
        ["train", "--out", "o"],
        ["eval", "--checkpoint", "c", "--tasks", "t", "--out", "o"],
        ["finetune"],
        ["scaling", "--presets", "debug", "--tokens", "1", "--data", "d", "--out", "o"],
        ["demo"],
    ):
        assert parser.parse_args(argv).precision == "auto", argv[0]
    assert FinetuneConfig(checkpoint="c", task="t", data="d", episodes=1, out="o").precision == "auto"
    assert ScalingConfig(presets=["debug"], tokens=1, data=["d"], out="o").precision == "auto"
    assert DemoConfig().precision == "auto"
