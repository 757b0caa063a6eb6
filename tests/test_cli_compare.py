"""`renderconf compare A B`: two image files in, every metric and the maps out."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner
from imagefiles import png_bomb, png_from_samples

from renderconf.cli import cli
from renderconf.imageio import read_image, write_image


def _pair(tmp_path: Path) -> tuple[Path, Path]:
    a = np.zeros((16, 12, 4), dtype=np.float32)
    a[..., :3] = 0.5
    a[..., 3] = 1.0
    b = a.copy()
    b[3, 5, 1] = 0.75  # one channel of one pixel differs by exactly 0.25
    pa, pb = tmp_path / "a.npy", tmp_path / "b.npy"
    write_image(pa, a)
    write_image(pb, b)
    return pa, pb


def test_compare_reports_the_difference_and_where(tmp_path: Path) -> None:
    pa, pb = _pair(tmp_path)
    res = CliRunner().invoke(cli, ["compare", str(pa), str(pb), "--json"])
    assert res.exit_code == 0, res.output
    m = json.loads(res.output)
    assert m["value"]["differing"] == 1
    assert m["value"]["max_abs_error"] == 0.25
    assert m["value"]["max_at"] == [5, 3]  # x from the left, y from the top
    assert m["deltae"]["max"] > 1.0  # a visible change of one pixel
    assert m["ssim"]["mean"] < 1.0


def test_identical_images_give_zero_error(tmp_path: Path) -> None:
    pa, _ = _pair(tmp_path)
    res = CliRunner().invoke(cli, ["compare", str(pa), str(pa), "--json"])
    m = json.loads(res.output)
    assert m["value"]["max_abs_error"] == 0.0
    assert m["deltae"]["max"] == 0.0
    assert m["flip"]["mean"] == 0.0


def test_maps_are_written(tmp_path: Path) -> None:
    pa, pb = _pair(tmp_path)
    out = tmp_path / "maps"
    res = CliRunner().invoke(cli, ["compare", str(pa), str(pb), "--out", str(out)])
    assert res.exit_code == 0, res.output
    for name in ("diff", "deltae", "ssim", "flip"):
        assert (out / f"{name}.png").exists()
    diff = np.load(out / "diff.npy")
    assert diff[3, 5, 1] == np.float32(0.25) and np.count_nonzero(diff) == 1
    png = read_image(out / "diff.png")  # scaled so that the largest difference is white
    assert png[3, 5, 1] == 1.0 and png[0, 0, 1] == 0.0


def test_different_sizes_are_a_usage_error(tmp_path: Path) -> None:
    pa, _ = _pair(tmp_path)
    small = tmp_path / "small.npy"
    write_image(small, np.zeros((4, 4, 4), dtype=np.float32))
    res = CliRunner().invoke(cli, ["compare", str(pa), str(small)])
    assert res.exit_code == 2
    assert "differ in size" in res.output and "Traceback" not in res.output


def test_a_png_bomb_is_a_usage_error(tmp_path: Path) -> None:
    """12000×12000 black pixels in about 420 KB: refused by its header, never decoded."""
    pa, _ = _pair(tmp_path)
    bomb = tmp_path / "bomb.png"
    bomb.write_bytes(png_bomb(12000, 12000))
    res = CliRunner().invoke(cli, ["compare", str(pa), str(bomb)])
    assert res.exit_code == 2, res.output
    assert f"{bomb}: too large: 12000×12000" in res.output
    assert "Traceback" not in res.output


def test_a_truncated_exr_is_a_usage_error(tmp_path: Path) -> None:
    pytest.importorskip("OpenEXR")
    img = np.full((16, 12, 4), 0.5, dtype=np.float32)
    whole = write_image(tmp_path / "whole.exr", img).read_bytes()
    cut = tmp_path / "cut.exr"
    cut.write_bytes(whole[:len(whole) - 10])
    res = CliRunner().invoke(cli, ["compare", str(tmp_path / "whole.exr"), str(cut)])
    assert res.exit_code == 2, res.output
    assert f"{cut}: truncated OpenEXR file" in res.output
    assert "Traceback" not in res.output


def test_16bit_pngs_are_compared_at_16_bits(tmp_path: Path) -> None:
    """Two 16-bit PNGs one step of 1/65535 apart in one sample: a difference that 8 bits
    would not see."""
    samples = np.full((4, 4, 3), 40000, dtype=np.uint16)
    (tmp_path / "a.png").write_bytes(png_from_samples(samples, colour_type=2))
    samples[2, 1, 0] += 1
    (tmp_path / "b.png").write_bytes(png_from_samples(samples, colour_type=2))
    res = CliRunner().invoke(cli, ["compare", str(tmp_path / "a.png"), str(tmp_path / "b.png"),
                                   "--json", "--encoding", "linear"])
    assert res.exit_code == 0, res.output
    m = json.loads(res.output)
    assert m["value"]["differing"] == 1
    assert m["value"]["max_at"] == [1, 2]
    step = float(np.float32(40001 / 65535) - np.float32(40000 / 65535))
    assert m["value"]["max_abs_error"] == pytest.approx(step, rel=1e-6)
