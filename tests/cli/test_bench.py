"""``fovmpc bench``'s options (the measurements are tested in tests/bench)."""

from __future__ import annotations

import argparse
import dataclasses

import pytest

from fovmpc.bench.common import BenchSizes


def test_cli_arguments() -> None:
    from fovmpc.cli.bench import _sizes_from_args, add_arguments

    parser = argparse.ArgumentParser()
    add_arguments(parser)
    args = parser.parse_args(["--quick", "--steps", "40", "--horizons", "10,30", "--out", "x"])
    sizes = _sizes_from_args(args)
    assert sizes.steps == 40 and sizes.horizons == (10, 30)
    assert sizes == dataclasses.replace(BenchSizes.quick(), steps=40, horizons=(10, 30), mc_workers=0)
    with pytest.raises(ValueError, match="--horizons"):
        _sizes_from_args(parser.parse_args(["--horizons", "10,x"]))
    with pytest.raises(ValueError, match="--steps"):
        _sizes_from_args(parser.parse_args(["--steps", "1"]))
