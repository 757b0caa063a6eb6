"""Image files: round trips for every format, orientation, quantisation, and clear errors."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from renderconf.errors import ImageError, UsageError
from renderconf.imageio import FORMATS, quantize8, read_image, write_image


def _image(h: int = 5, w: int = 7, seed: int = 1) -> np.ndarray:
    """A non-symmetric test image: every pixel different, values in [0, 1]."""
    rng = np.random.default_rng(seed)
    img = rng.uniform(0.0, 1.0, (h, w, 4)).astype(np.float32)
    img[0, 0] = (1.0, 0.0, 0.0, 0.5)  # a known top-left pixel
    img[-1, -1] = (0.0, 0.0, 1.0, 1.0)  # and a known bottom-right one
    return img


@pytest.mark.parametrize("fmt", ["npy", "exr"])
def test_exact_formats_round_trip(tmp_path: Path, fmt: str) -> None:
    img = _image()
    img[1, 1] = (2.5, -0.25, 1e-8, 7.0)  # float files keep values outside [0, 1]
    path = write_image(tmp_path / f"frame.{fmt}", img)
    back = read_image(path)
    assert back.dtype == np.float32
    assert back.shape == img.shape
    np.testing.assert_array_equal(back, img)


def test_pfm_round_trip_rgb_and_alpha_one(tmp_path: Path) -> None:
    img = _image()
    img[2, 3, :3] = (3.0, -1.0, 0.125)
    back = read_image(write_image(tmp_path / "frame.pfm", img))
    assert back.dtype == np.float32 and back.shape == img.shape
    np.testing.assert_array_equal(back[..., :3], img[..., :3])
    np.testing.assert_array_equal(back[..., 3], 1.0)  # PFM has no alpha


def test_pfm_bytes_are_bottom_up_little_endian(tmp_path: Path) -> None:
    """Check the file itself, not just our own reader: the 'PF' header, scale −1, and the
    last row in the file is the image's top row."""
    img = _image(h=3, w=4)
    path = write_image(tmp_path / "frame.pfm", img)
    data = path.read_bytes()
    header = b"PF\n4 3\n-1.0\n"
    assert data.startswith(header)
    body = np.frombuffer(data[len(header):], dtype="<f4").reshape(3, 4, 3)
    np.testing.assert_array_equal(body[-1, 0], (1.0, 0.0, 0.0))  # top-left, stored last
    np.testing.assert_array_equal(body[0, -1], (0.0, 0.0, 1.0))  # bottom-right, stored first
    np.testing.assert_array_equal(body[::-1], img[..., :3])


def test_pfm_read_puts_row_zero_at_top(tmp_path: Path) -> None:
    """A hand-written 2×2 PFM (rows bottom-up): the first row in the file is the bottom."""
    bottom = [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0]]
    top = [[1.0, 0.0, 0.0], [1.0, 1.0, 1.0]]
    path = tmp_path / "hand.pfm"
    path.write_bytes(b"PF\n2 2\n-1.0\n" + np.array([bottom, top], dtype="<f4").tobytes())
    img = read_image(path)
    np.testing.assert_array_equal(img[0, 0], (1.0, 0.0, 0.0, 1.0))
    np.testing.assert_array_equal(img[1, 0], (0.0, 0.0, 1.0, 1.0))


def test_pfm_big_endian_and_greyscale(tmp_path: Path) -> None:
    path = tmp_path / "grey.pfm"
    rows = np.array([[0.25, 0.5], [0.75, 1.0]], dtype=">f4")  # bottom row first
    path.write_bytes(b"Pf\n2 2\n1.0\n" + rows.tobytes())
    img = read_image(path)
    np.testing.assert_array_equal(img[0, :, 0], (0.75, 1.0))
    np.testing.assert_array_equal(img[1, 1, :3], (0.5, 0.5, 0.5))


def test_pillow_reads_a_greyscale_pfm_like_ours(tmp_path: Path) -> None:
    """Pillow (an independent reader) agrees about orientation for the formats it reads."""
    grey = np.arange(12, dtype=np.float32).reshape(3, 4)
    Image.fromarray(grey, mode="F").save(tmp_path / "pillow.pfm")
    img = read_image(tmp_path / "pillow.pfm")
    np.testing.assert_array_equal(img[..., 0], grey)


def test_exr_read_back_with_openexr_directly(tmp_path: Path) -> None:
    openexr = pytest.importorskip("OpenEXR")
    img = _image()
    path = write_image(tmp_path / "frame.exr", img)
    with openexr.File(str(path), separate_channels=True) as f:
        channels = f.channels()
        assert sorted(channels) == ["A", "B", "G", "R"]
        for i, name in enumerate("RGBA"):
            pixels = channels[name].pixels
            assert pixels.dtype == np.float32
            np.testing.assert_array_equal(pixels, img[..., i])
        assert f.header()["dataWindow"][1].tolist() == [img.shape[1] - 1, img.shape[0] - 1]


def test_exr_written_elsewhere_with_rgb_half_channels(tmp_path: Path) -> None:
    openexr = pytest.importorskip("OpenEXR")
    rgb = _image()[..., :3].astype(np.float16)
    path = tmp_path / "half.exr"
    openexr.File({"type": openexr.scanlineimage}, {"RGB": rgb}).write(str(path))
    img = read_image(path)
    np.testing.assert_array_equal(img[..., :3], rgb.astype(np.float32))
    np.testing.assert_array_equal(img[..., 3], 1.0)


def test_png_round_trip_within_one_step(tmp_path: Path) -> None:
    img = _image()
    back = read_image(write_image(tmp_path / "frame.png", img))
    assert back.dtype == np.float32 and back.shape == img.shape
    assert np.abs(back - img).max() <= 0.5 / 255 + 1e-7
    np.testing.assert_array_equal(back[0, 0], np.array((255, 0, 0, 128), np.float32) / 255)


def test_png_quantisation_rule_seen_by_pillow(tmp_path: Path) -> None:
    """floor(255·v + 0.5) after clamping; NaN → 0; checked on the file through Pillow."""
    values = [0.0, 0.4 / 255, 0.5 / 255, 0.5, 127.5 / 255, 1.0, 1.5, -0.2, float("nan"),
              0.735357, 0.2, 0.9999]
    expected = [0, 0, 1, 128, 128, 255, 255, 0, 0, 188, 51, 255]
    img = np.zeros((1, len(values), 4), dtype=np.float32)
    img[0, :, 0] = values
    img[..., 3] = 1.0
    write_image(tmp_path / "q.png", img)
    with Image.open(tmp_path / "q.png") as im:
        assert im.mode == "RGBA"
        got = np.asarray(im)[0, :, 0].tolist()
    assert got == expected
    assert quantize8(np.asarray(values, dtype=np.float32)).tolist() == expected


def test_png_rows_are_top_down(tmp_path: Path) -> None:
    img = _image()
    write_image(tmp_path / "o.png", img)
    with Image.open(tmp_path / "o.png") as im:
        assert im.size == (img.shape[1], img.shape[0])
        assert im.getpixel((0, 0)) == (255, 0, 0, 128)
        assert im.getpixel((img.shape[1] - 1, img.shape[0] - 1)) == (0, 0, 255, 255)


def test_png_linear_values_get_srgb_encoded_when_asked(tmp_path: Path) -> None:
    img = np.full((1, 2, 4), 0.5, dtype=np.float32)
    write_image(tmp_path / "lin.png", img, encoding_done=False)
    write_image(tmp_path / "enc.png", img)
    with Image.open(tmp_path / "lin.png") as a, Image.open(tmp_path / "enc.png") as b:
        assert a.getpixel((0, 0)) == (188, 188, 188, 128)  # sRGB(0.5) = 0.735357; alpha kept
        assert b.getpixel((0, 0)) == (128, 128, 128, 128)


def test_png_from_elsewhere_rgb_and_grey(tmp_path: Path) -> None:
    Image.new("RGB", (3, 2), (10, 20, 30)).save(tmp_path / "rgb.png")
    Image.new("L", (3, 2), 51).save(tmp_path / "grey.png")
    rgb = read_image(tmp_path / "rgb.png")
    grey = read_image(tmp_path / "grey.png")
    assert rgb.shape == grey.shape == (2, 3, 4)
    np.testing.assert_allclose(rgb[1, 2], (10 / 255, 20 / 255, 30 / 255, 1.0), rtol=1e-6)
    np.testing.assert_allclose(grey[0, 0], (0.2, 0.2, 0.2, 1.0), rtol=1e-6)


def test_rgb_input_gets_alpha_one(tmp_path: Path) -> None:
    rgb = _image()[..., :3]
    back = read_image(write_image(tmp_path / "rgb.npy", rgb))
    np.testing.assert_array_equal(back[..., :3], rgb)
    np.testing.assert_array_equal(back[..., 3], 1.0)


def test_npy_is_plain_numpy_float32_top_down(tmp_path: Path) -> None:
    img = _image()
    write_image(tmp_path / "f.npy", img.astype(np.float64))
    raw = np.load(tmp_path / "f.npy")
    assert raw.dtype == np.float32 and raw.shape == img.shape
    np.testing.assert_array_equal(raw[0, 0], (1.0, 0.0, 0.0, 0.5))


def test_write_creates_the_folder(tmp_path: Path) -> None:
    path = write_image(tmp_path / "a" / "b" / "f.png", _image())
    assert path.is_file()


@pytest.mark.parametrize("name", ["frame.tif", "frame", "frame.jpeg"])
def test_unknown_extension_is_a_usage_error(tmp_path: Path, name: str) -> None:
    with pytest.raises(UsageError, match="unknown image format") as info:
        write_image(tmp_path / name, _image())
    assert str(tmp_path / name) in str(info.value)
    with pytest.raises(ImageError, match=re.escape("expected one of .npy, .pfm, .exr, .png")):
        read_image(tmp_path / name)


@pytest.mark.parametrize("fmt", FORMATS)
def test_missing_file_names_the_path(tmp_path: Path, fmt: str) -> None:
    path = tmp_path / f"missing.{fmt}"
    with pytest.raises(ImageError, match="no such file") as info:
        read_image(path)
    assert info.value.path == str(path)
    assert str(info.value).startswith(str(path))


@pytest.mark.parametrize("fmt", FORMATS)
def test_file_that_is_not_its_format(tmp_path: Path, fmt: str) -> None:
    path = tmp_path / f"junk.{fmt}"
    path.write_bytes(b"this is not an image at all\n" * 4)
    with pytest.raises(ImageError) as info:
        read_image(path)
    assert str(info.value).startswith(str(path))
    assert "not a" in str(info.value)


def test_truncated_pfm(tmp_path: Path) -> None:
    path = tmp_path / "short.pfm"
    path.write_bytes(b"PF\n4 4\n-1.0\n" + b"\0" * 20)
    with pytest.raises(ImageError, match="truncated"):
        read_image(path)


def test_npy_of_the_wrong_shape(tmp_path: Path) -> None:
    np.save(tmp_path / "flat.npy", np.zeros((4, 4)))
    with pytest.raises(ImageError, match=r"expected an H×W×4 array"):
        read_image(tmp_path / "flat.npy")


def test_wrong_array_shape_is_a_programming_error(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="H×W×4"):
        write_image(tmp_path / "x.npy", np.zeros((4, 4, 2)))


def test_quantize_ties_round_up() -> None:
    """Exact ties (255·v = k + ½) go up, as floor(255·v + 0.5) says; round-half-even would
    send 2.5 to 2."""
    ties = np.array([(k + 0.5) / 255 for k in range(8)], dtype=np.float64)
    assert quantize8(ties).tolist() == list(range(1, 9))
