"""Image files: round trips for every format, orientation, quantisation, clear errors, and
reading files an untrusted program wrote without trusting them."""

from __future__ import annotations

import os
import re
import struct
import subprocess
import sys
import textwrap
import threading
import types
import zlib
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from imagefiles import (
    png_bomb,
    png_chunk,
    png_from_samples,
    png_with_excess_data,
    with_chunk_after_ihdr,
)
from PIL import Image

from renderconf import imageio
from renderconf.errors import ImageError, UsageError
from renderconf.imageio import (
    FORMATS,
    ImageMissing,
    quantize8,
    read_image,
    read_untrusted,
    write_image,
)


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


# --- reading safely: files an untrusted program wrote ------------------------------------

BOMB_SIZE = 12000  # 12000×12000 RGB: 432 MB inflated, 1.7 GB as float32 RGB, ≈ 420 KB on disk
HUGE_FOR_7X5 = r"wrong size: expected 7×5 \(width×height\), got 100000×100000"


@pytest.fixture(scope="module")
def bomb(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("bomb") / "output.png"
    path.write_bytes(png_bomb(BOMB_SIZE, BOMB_SIZE))
    return path


def _untrusted(path: Path, fmt: str = "png", *, width: int = 7, height: int = 5,
               max_bytes: int = 1 << 20) -> np.ndarray:
    return read_untrusted(path, width=width, height=height, max_bytes=max_bytes,
                          file_format=fmt)


@pytest.mark.parametrize("fmt", FORMATS)
def test_untrusted_reads_what_was_written(tmp_path: Path, fmt: str) -> None:
    img = _image()
    path = write_image(tmp_path / f"output.{fmt}", img)
    got = _untrusted(path, fmt)
    np.testing.assert_array_equal(got, read_image(path))
    assert got.shape == (5, 7, 4) and got.dtype == np.float32


def test_untrusted_refuses_a_link_and_never_reads_its_target(tmp_path: Path) -> None:
    """The target is a real, valid image of the right size elsewhere: following the link
    would read it and succeed."""
    target = write_image(tmp_path / "elsewhere" / "reference.png", _image())
    job = tmp_path / "job"
    job.mkdir()
    (job / "output.png").symlink_to(target)
    (job / "dangling.png").symlink_to(tmp_path / "nothing-here.png")
    for name in ("output.png", "dangling.png"):
        with pytest.raises(ImageError, match="is a link") as info:
            _untrusted(job / name)
        assert info.value.path == str(job / name)
    assert read_image(job / "output.png").shape == (5, 7, 4)  # a user's link is followed


def test_untrusted_refuses_a_hard_link(tmp_path: Path) -> None:
    original = write_image(tmp_path / "reference.png", _image())
    os.link(original, tmp_path / "output.png")
    with pytest.raises(ImageError, match="has 2 hard links"):
        _untrusted(tmp_path / "output.png")


def _without_hanging(read: Callable[[], object], fifo: Path) -> BaseException | None:
    """Run ``read`` in a thread; if it is still blocked after a minute, open the FIFO for
    writing (so the reader sees end of file and the thread ends) and fail."""
    caught: list[BaseException] = []

    def run() -> None:
        try:
            read()
        except BaseException as exc:
            caught.append(exc)

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    thread.join(timeout=60)
    if thread.is_alive():
        os.close(os.open(fifo, os.O_WRONLY))
        thread.join(timeout=60)
        pytest.fail("reading a FIFO blocked")
    return caught[0] if caught else None


@pytest.mark.parametrize("reader", ["untrusted", "user"])
def test_a_fifo_is_refused_without_blocking(tmp_path: Path, reader: str) -> None:
    fifo = tmp_path / "output.png"
    os.mkfifo(fifo)
    read = (lambda: _untrusted(fifo)) if reader == "untrusted" else (lambda: read_image(fifo))
    error = _without_hanging(read, fifo)
    assert isinstance(error, ImageError), error
    assert "not a regular file (a FIFO)" in str(error)


def test_a_directory_is_refused(tmp_path: Path) -> None:
    (tmp_path / "output.png").mkdir()
    for read in (lambda: _untrusted(tmp_path / "output.png"),
                 lambda: read_image(tmp_path / "output.png")):
        with pytest.raises(ImageError, match=r"not a regular file \(a directory\)"):
            read()


def test_untrusted_missing_file_is_told_apart(tmp_path: Path) -> None:
    with pytest.raises(ImageMissing, match="no such file"):
        _untrusted(tmp_path / "output.png")


def test_untrusted_file_over_the_byte_limit(tmp_path: Path) -> None:
    path = write_image(tmp_path / "output.npy", _image())
    size = path.stat().st_size
    assert _untrusted(path, "npy", max_bytes=size).shape == (5, 7, 4)
    with pytest.raises(ImageError, match=f"is {size} bytes, over the limit of {size - 1}"):
        _untrusted(path, "npy", max_bytes=size - 1)


def test_untrusted_png_bomb_is_refused_by_its_header_with_little_memory(bomb: Path) -> None:
    """The bomb would take 1.7 GB as float32 RGB (and 432 MB just inflated). A fresh
    interpreter reads it as a 64×48 output and reports its own peak resident size (VmHWM:
    the high-water mark of this process's memory, from the kernel)."""
    if not Path("/proc/self/status").exists():
        pytest.skip("needs /proc to measure the peak resident size")
    assert bomb.stat().st_size < 1 << 20
    script = textwrap.dedent("""
        import sys
        from renderconf.errors import ImageError
        from renderconf.imageio import read_untrusted
        try:
            read_untrusted(sys.argv[1], width=64, height=48, max_bytes=64 << 20,
                           file_format="png")
        except ImageError as exc:
            print("refused:", exc.what)
        with open("/proc/self/status") as fh:
            print(next(line for line in fh if line.startswith("VmHWM:")))
    """)
    done = subprocess.run([sys.executable, "-c", script, str(bomb)], capture_output=True,
                          text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr
    peak_kib = int(re.search(r"VmHWM:\s*(\d+) kB", done.stdout).group(1))
    decoded = BOMB_SIZE * BOMB_SIZE * 3 * 4
    assert decoded > 1_700_000_000
    assert peak_kib * 1024 < 300_000_000, f"peak resident size {peak_kib} KiB"
    assert "refused: wrong size: expected 64×48 (width×height), got 12000×12000" in done.stdout


def test_user_png_bomb_is_refused_by_its_header(bomb: Path) -> None:
    with pytest.raises(ImageError, match=r"too large: 12000×12000 would take 2197 MiB "
                                         r"decoded, over the limit of 1024 MiB"):
        read_image(bomb)


def test_image_data_that_inflate_past_the_header_are_refused(tmp_path: Path) -> None:
    """A 64×48 16-bit header, image data that inflate to 64 MiB more: refused while
    inflating in steps, before any decoder sees it."""
    path = tmp_path / "output.png"
    path.write_bytes(png_with_excess_data(64, 48, 64 << 20))
    assert path.stat().st_size < 1 << 20
    for read in (lambda: read_image(path), lambda: _untrusted(path, width=64, height=48)):
        with pytest.raises(ImageError, match="inflate past the 18480 bytes its header"):
            read()


def test_a_compressed_text_chunk_bomb_is_never_inflated(tmp_path: Path) -> None:
    """A zTXt chunk of 16 KB that inflates to 16 MB (Pillow refuses it with a
    ValueError): text chunks are dropped unread, the pixels read as they are."""
    Image.new("RGB", (6, 4), (10, 20, 30)).save(tmp_path / "plain.png")
    ztxt = png_chunk(b"zTXt", b"Comment\0\0" + zlib.compress(bytes(16 << 20), 9))
    path = tmp_path / "text.png"
    path.write_bytes(with_chunk_after_ihdr((tmp_path / "plain.png").read_bytes(), ztxt))
    img = read_image(path)
    np.testing.assert_allclose(img[3, 5], (10 / 255, 20 / 255, 30 / 255, 1.0), rtol=1e-6)


def test_truncated_png_anywhere(tmp_path: Path) -> None:
    whole = write_image(tmp_path / "whole.png", _image(h=24, w=32, seed=3)).read_bytes()
    cut = tmp_path / "cut.png"
    for end in (12, 30, 50, len(whole) // 2, len(whole) - 20, len(whole) - 1):
        cut.write_bytes(whole[:end])
        with pytest.raises(ImageError, match="truncated PNG file") as info:
            read_image(cut)
        assert info.value.path == str(cut)


def test_png_with_a_bad_crc(tmp_path: Path) -> None:
    data = bytearray(write_image(tmp_path / "good.png", _image()).read_bytes())
    data[-20] ^= 0xFF  # inside the last IDAT chunk's payload
    (tmp_path / "bad.png").write_bytes(bytes(data))
    with pytest.raises(ImageError, match="bad CRC in its IDAT chunk"):
        read_image(tmp_path / "bad.png")


def test_untrusted_wrong_channel_count(tmp_path: Path) -> None:
    Image.new("L", (7, 5), 51).save(tmp_path / "output.png")
    with pytest.raises(ImageError, match="has 1 channel, expected 3 or 4"):
        _untrusted(tmp_path / "output.png")
    assert read_image(tmp_path / "output.png")[0, 0, 0] == np.float32(0.2)  # users may


# --- 16-bit PNGs -------------------------------------------------------------------------


def test_16bit_rgb_png_reads_every_bit(tmp_path: Path) -> None:
    """Written by hand (zlib, big-endian samples): values that 8 bits cannot hold."""
    samples = np.array([[[1, 40000, 65535], [0, 256, 255]],
                        [[32768, 32767, 2], [65534, 12345, 54321]]], dtype=np.uint16)
    path = tmp_path / "deep.png"
    path.write_bytes(png_from_samples(samples, colour_type=2))
    img = read_image(path)
    assert img.dtype == np.float32 and img.shape == (2, 2, 4)
    np.testing.assert_array_equal(img[..., :3], (samples / 65535.0).astype(np.float32))
    assert img[0, 0, 0] == np.float32(1 / 65535) and img[0, 0, 1] == np.float32(40000 / 65535)
    np.testing.assert_array_equal(img[..., 3], 1.0)
    np.testing.assert_array_equal(_untrusted(path, width=2, height=2), img)


def test_16bit_rgba_and_grey_pngs(tmp_path: Path) -> None:
    rgba = np.array([[[1, 2, 3, 40000], [65535, 0, 7, 1]]], dtype=np.uint16)
    (tmp_path / "rgba.png").write_bytes(png_from_samples(rgba, colour_type=6))
    np.testing.assert_array_equal(read_image(tmp_path / "rgba.png"),
                                  (rgba / 65535.0).astype(np.float32))
    grey = np.array([[[1], [40000], [65535]]], dtype=np.uint16)
    (tmp_path / "grey.png").write_bytes(png_from_samples(grey, colour_type=0))
    img = read_image(tmp_path / "grey.png")
    expected = (grey[..., 0] / 65535.0).astype(np.float32)
    for c in range(3):
        np.testing.assert_array_equal(img[..., c], expected)
    np.testing.assert_array_equal(img[..., 3], 1.0)


def test_interlaced_16bit_grey_alpha_png(tmp_path: Path) -> None:
    """Adam7 interlacing at an odd size (some passes are empty), written by pypng."""
    import png

    rng = np.random.default_rng(7)
    values = rng.integers(0, 65536, (5, 7, 2), dtype=np.uint16)
    with (tmp_path / "la.png").open("wb") as fh:
        png.Writer(7, 5, greyscale=True, alpha=True, bitdepth=16, interlace=True).write(
            fh, values.reshape(5, 14).tolist())
    img = read_image(tmp_path / "la.png")
    np.testing.assert_array_equal(img[..., 0], (values[..., 0] / 65535.0).astype(np.float32))
    np.testing.assert_array_equal(img[..., 2], img[..., 0])
    np.testing.assert_array_equal(img[..., 3], (values[..., 1] / 65535.0).astype(np.float32))


def test_palette_png_with_transparency(tmp_path: Path) -> None:
    im = Image.new("P", (3, 2), 1)
    im.putpalette([255, 0, 0, 0, 0, 255])
    im.putpixel((2, 1), 0)
    im.info["transparency"] = bytes([128, 255])
    im.save(tmp_path / "pal.png", transparency=bytes([128, 255]))
    img = read_image(tmp_path / "pal.png")
    np.testing.assert_allclose(img[0, 0], (0.0, 0.0, 1.0, 1.0))
    np.testing.assert_allclose(img[1, 2], (1.0, 0.0, 0.0, 128 / 255), rtol=1e-6)


# --- truncated and oversized float files and arrays --------------------------------------


def test_truncated_exr_anywhere(tmp_path: Path) -> None:
    pytest.importorskip("OpenEXR")
    whole = write_image(tmp_path / "whole.exr", _image(h=48, w=64)).read_bytes()
    cut = tmp_path / "cut.exr"
    for end in (6, 100, 340, len(whole) // 2, len(whole) - 10, len(whole) - 1):
        cut.write_bytes(whole[:end])
        with pytest.raises(ImageError, match="truncated OpenEXR file") as info:
            read_image(cut)
        assert info.value.path == str(cut)


def _exr_with_data_window(tmp_path: Path, width: int, height: int) -> Path:
    """A real EXR whose dataWindow attribute is rewritten to ``width``×``height``."""
    data = write_image(tmp_path / "small.exr", _image()).read_bytes()
    key = b"dataWindow\0box2i\0" + struct.pack("<i", 16)
    at = data.index(key) + len(key)
    box = struct.pack("<4i", 0, 0, width - 1, height - 1)
    path = tmp_path / "output.exr"
    path.write_bytes(data[:at] + box + data[at + 16:])
    return path


def test_exr_declaring_a_huge_image(tmp_path: Path) -> None:
    pytest.importorskip("OpenEXR")
    path = _exr_with_data_window(tmp_path, 100000, 100000)
    with pytest.raises(ImageError, match="too large: 100000×100000"):
        read_image(path)
    with pytest.raises(ImageError, match=HUGE_FOR_7X5):
        _untrusted(path, "exr")


def test_untrusted_exr_with_extra_channels(tmp_path: Path) -> None:
    openexr = pytest.importorskip("OpenEXR")
    planes = {c: _image()[..., 0] for c in ("R", "G", "B", "A", "Z")}
    openexr.File({"type": openexr.scanlineimage}, planes).write(str(tmp_path / "output.exr"))
    with pytest.raises(ImageError, match="has 5 channels, expected 3 or 4"):
        _untrusted(tmp_path / "output.exr", "exr")


def test_multi_part_exr_is_refused(tmp_path: Path) -> None:
    openexr = pytest.importorskip("OpenEXR")
    plane = _image()[..., 0]
    parts = [openexr.Part({"type": openexr.scanlineimage}, {"R": plane, "G": plane,
                                                             "B": plane}, name=n)
             for n in ("a", "b")]
    openexr.File(parts).write(str(tmp_path / "two.exr"))
    with pytest.raises(ImageError, match="multi-part"):
        read_image(tmp_path / "two.exr")


def test_exr_through_a_private_copy_when_streams_are_not_read(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """An OpenEXR package that reads only from a path gets a 0600 copy in a 0700 folder,
    gone afterwards."""
    openexr = pytest.importorskip("OpenEXR")
    img = _image()
    path = write_image(tmp_path / "frame.exr", img)
    seen: list[tuple[Path, int, int]] = []

    def path_only(source: object, **kwargs: object) -> object:
        if not isinstance(source, str):
            raise TypeError("incompatible constructor arguments")
        copy = Path(source)
        seen.append((copy, copy.stat().st_mode & 0o777, copy.parent.stat().st_mode & 0o777))
        return openexr.File(source, **kwargs)

    monkeypatch.setattr(imageio, "_openexr",
                        lambda: types.SimpleNamespace(File=path_only))
    np.testing.assert_array_equal(read_image(path), img)
    [(copy, file_mode, folder_mode)] = seen
    assert (file_mode, folder_mode) == (0o600, 0o700)
    assert copy != path and not copy.parent.exists()


def test_pfm_declaring_a_huge_image(tmp_path: Path) -> None:
    path = tmp_path / "output.pfm"
    path.write_bytes(b"PF\n100000 100000\n-1.0\n" + b"\0" * 64)
    with pytest.raises(ImageError, match="too large: 100000×100000"):
        read_image(path)
    with pytest.raises(ImageError, match=HUGE_FOR_7X5):
        _untrusted(path, "pfm")


def test_pfm_with_a_size_of_thousands_of_digits(tmp_path: Path) -> None:
    path = tmp_path / "digits.pfm"
    path.write_bytes(b"PF\n" + b"9" * 5000 + b" 1\n-1.0\n" + b"\0" * 64)
    with pytest.raises(ImageError, match="not a PFM file"):
        read_image(path)


def test_truncated_pfm_for_the_untrusted_reader(tmp_path: Path) -> None:
    path = tmp_path / "output.pfm"
    path.write_bytes(b"PF\n7 5\n-1.0\n" + b"\0" * (7 * 5 * 12 - 1))
    with pytest.raises(ImageError, match=r"truncated PFM file \(expected 420 bytes"):
        _untrusted(path, "pfm")


def _npy_header_only(path: Path, shape: tuple[int, ...], descr: str = "<f4") -> Path:
    """An NPY file with NumPy's own header for ``shape`` and no data."""
    from numpy.lib import format as npy

    with path.open("wb") as fh:
        npy.write_array_header_1_0(fh, {"descr": descr, "fortran_order": False,
                                        "shape": shape})
    return path


def test_npy_declaring_a_huge_shape_allocates_nothing(tmp_path: Path) -> None:
    path = _npy_header_only(tmp_path / "output.npy", (100000, 100000, 4))
    with pytest.raises(ImageError, match="too large: 100000×100000"):
        read_image(path)
    with pytest.raises(ImageError, match=HUGE_FOR_7X5):
        _untrusted(path, "npy")


def test_npy_truncated_and_empty(tmp_path: Path) -> None:
    short = _npy_header_only(tmp_path / "short.npy", (5, 7, 4))
    with short.open("ab") as fh:
        fh.write(b"\0" * (5 * 7 * 4 * 4 - 1))
    with pytest.raises(ImageError, match="truncated NumPy array file"):
        read_image(short)
    empty = _npy_header_only(tmp_path / "empty.npy", (0, 7, 4))
    with pytest.raises(ImageError, match=r"got shape \(0, 7, 4\)"):
        read_image(empty)


def test_npy_with_a_huge_header(tmp_path: Path) -> None:
    path = tmp_path / "header.npy"
    path.write_bytes(b"\x93NUMPY\x02\x00" + struct.pack("<I", 1 << 31) + b"{" * 64)
    with pytest.raises(ImageError, match="not a NumPy array file"):
        read_image(path)


def test_npy_fortran_order_and_big_endian(tmp_path: Path) -> None:
    img = _image().astype(">f8")
    np.save(tmp_path / "f.npy", np.asfortranarray(img))
    np.testing.assert_array_equal(read_image(tmp_path / "f.npy"), img.astype(np.float32))
