"""OpenEXR SH textures: names, on-disk order, round trips, determinism, errors."""

from __future__ import annotations

import os
import struct

import numpy as np
import OpenImageIO as oiio
import pytest

import prtusd
from prtusd.core.errors import PrtError
from prtusd.store import textures as T

# Rounding a float32 to IEEE half keeps 11 significant bits: the relative
# error of a normal number is at most 2^-11; below 2^-14 (subnormals) the
# absolute error is at most half the spacing 2^-24, i.e. 2^-25.
HALF_REL = 2.0**-11
HALF_ABS = 2.0**-25


def _exr_header(path):
    """{attribute name: raw bytes} and the stored channel list, parsed from the EXR header."""
    data = open(path, "rb").read()
    assert data[:4] == b"\x76\x2f\x31\x01", "not an OpenEXR file"
    pos, attrs = 8, {}
    while data[pos] != 0:
        end = data.index(b"\0", pos)
        name = data[pos:end].decode()
        tend = data.index(b"\0", end + 1)
        (size,) = struct.unpack_from("<i", data, tend + 1)
        attrs[name] = data[tend + 5 : tend + 5 + size]
        pos = tend + 5 + size
    chlist, channels, p = attrs["channels"], [], 0
    while chlist[p] != 0:
        end = chlist.index(b"\0", p)
        channels.append(chlist[p:end].decode())
        p = end + 1 + 16  # pixel type, pLinear, reserved, xSampling, ySampling
    return attrs, channels


@pytest.fixture
def rng():
    return np.random.default_rng(20220322)


# -- names ---------------------------------------------------------------------


def test_transfer_names_sort_in_coefficient_order():
    names = T.channel_names(5)
    assert names[0] == "sh00" and names[-1] == "sh24" and len(names) == 25
    assert sorted(names) == names
    # k - 1 = 99 still has two digits; k - 1 = 120 needs three.
    assert T.channel_names(10)[-1] == "sh99" and sorted(T.channel_names(10)) == T.channel_names(10)
    big = T.channel_names(11)
    assert big[:2] == ["sh000", "sh001"] and big[-1] == "sh120" and sorted(big) == big
    assert T.channel_names(1) == ["sh00"]


def test_interreflection_names_group_by_coefficient():
    names = T.channel_names(3, "interreflection")
    assert names[:4] == ["sh00.R", "sh00.G", "sh00.B", "sh01.R"] and len(names) == 27
    # Sorted (OpenEXR's order) the layers still come in coefficient order;
    # within a layer the sort gives B, G, R, which by-name reading undoes.
    layers = [n.split(".")[0] for n in sorted(names)]
    assert layers == sorted(layers) and layers[::3] == T.channel_names(3)
    assert sorted(names)[:3] == ["sh00.B", "sh00.G", "sh00.R"]


def test_stored_channel_order_is_name_order(tmp_path, rng):
    t0, t1 = tmp_path / "t0.exr", tmp_path / "t1.exr"
    T.write_sh_texture(t0, rng.normal(size=(2, 2, 121)), bands=11)
    T.write_sh_texture(t1, rng.normal(size=(2, 2, 4, 3)), bands=2, kind="interreflection")
    assert _exr_header(t0)[1] == T.channel_names(11)  # sorted on disk == coefficient order
    assert _exr_header(t1)[1] == sorted(T.channel_names(2, "interreflection"))


# -- round trips ---------------------------------------------------------------


def test_float_round_trip_is_exact(tmp_path, rng):
    data = rng.normal(size=(7, 5, 25)).astype(np.float32)
    path = T.write_sh_texture(tmp_path / "t.exr", data, bands=5, precision="float")
    tex = T.read_sh_texture(path)
    assert tex.data.dtype == np.float32 and tex.data.shape == (7, 5, 25)
    np.testing.assert_array_equal(tex.data, data)
    assert (tex.bands, tex.kind, tex.precision, tex.basis) == (5, "transfer", "float", T.BASIS)
    assert tex.version == prtusd.__version__
    assert (tex.width, tex.height, tex.channels) == (5, 7, 25)


def test_half_round_trip_within_half_rounding(tmp_path, rng):
    data = (rng.normal(size=(6, 6, 9, 3)) * np.logspace(-6, 4, 9)[None, None, :, None]).astype(np.float32)
    T.write_sh_texture(tmp_path / "t.exr", data, bands=3, kind="interreflection")
    tex = T.read_sh_texture(tmp_path / "t.exr", expect_bands=3, expect_kind="interreflection")
    assert tex.precision == "half" and tex.data.shape == (6, 6, 9, 3)
    assert np.all(np.abs(tex.data - data) <= HALF_REL * np.abs(data) + HALF_ABS)


def test_reading_goes_by_name_not_position(tmp_path, rng):
    data = rng.normal(size=(3, 4, 9, 3)).astype(np.float32)
    order = rng.permutation(27)
    path = tmp_path / "scrambled.exr"
    T.write_sh_texture_to(path, data, bands=3, kind="interreflection", precision="float", channel_order=order)
    np.testing.assert_array_equal(T.read_sh_texture(path).data, data)


def test_rows_are_written_as_given_top_first(tmp_path):
    data = np.zeros((4, 3, 1), np.float32)
    data[:, :, 0] = np.arange(4)[:, None]  # row index as value
    T.write_sh_texture(tmp_path / "rows.exr", data, bands=1, precision="float")
    inp = oiio.ImageInput.open(str(tmp_path / "rows.exr"))
    first = inp.read_scanline(0, 0, "float")
    inp.close()
    assert np.all(first == 0.0)  # OIIO scanline 0 (the image top) is data[0]


def test_metadata_round_trip_and_reserved_keys(tmp_path, rng):
    data = rng.normal(size=(2, 2, 4)).astype(np.float32)
    meta = {"inputHash": "abc", "samples": 256, "scale": 0.5}
    T.write_sh_texture(tmp_path / "m.exr", data, bands=2, metadata=meta)
    assert T.read_sh_texture(tmp_path / "m.exr").metadata == meta
    with pytest.raises(ValueError, match="reserved"):
        T.write_sh_texture(tmp_path / "r.exr", data, bands=2, metadata={"bands": 3})


# -- determinism ---------------------------------------------------------------


def test_same_inputs_same_bytes_and_no_timestamp(tmp_path, rng):
    data = rng.normal(size=(16, 16, 25)).astype(np.float32)
    a = T.write_sh_texture(tmp_path / "a.exr", data, bands=5, metadata={"inputHash": "h"})
    b = T.write_sh_texture(tmp_path / "b.exr", data, bands=5, metadata={"inputHash": "h"})
    assert a.read_bytes() == b.read_bytes()
    attrs, _ = _exr_header(a)
    assert "capDate" not in attrs and "software" not in attrs and "utcOffset" not in attrs
    assert attrs["compression"] == b"\x03"  # ZIP_COMPRESSION, lossless
    assert {"prt:bands", "prt:kind", "prt:basis", "prt:version", "prt:inputHash"} <= set(attrs)


# -- half range ----------------------------------------------------------------


def test_half_overflow_is_detected_never_written_as_inf(tmp_path):
    data = np.zeros((2, 2, 1), np.float32)
    data[0, 0, 0] = T.HALF_MAX
    assert not T.needs_float(data)
    T.write_sh_texture(tmp_path / "ok.exr", data, bands=1)
    assert T.read_sh_texture(tmp_path / "ok.exr").data[0, 0, 0] == T.HALF_MAX

    data[1, 1, 0] = -70000.0
    assert T.needs_float(data)
    with pytest.raises(T.HalfOverflow) as info:
        T.write_sh_texture(tmp_path / "big.exr", data, bands=1)
    assert info.value.count == 1 and info.value.max_abs == 70000.0
    assert os.listdir(tmp_path) == ["ok.exr"], "a refused write leaves no file"
    T.write_sh_texture(tmp_path / "big.exr", data, bands=1, precision="float")
    assert T.read_sh_texture(tmp_path / "big.exr").data[1, 1, 0] == -70000.0


@pytest.mark.parametrize(
    "shape, kind",
    [((2, 2, 8), "transfer"), ((2, 2, 9), "interreflection"), ((2, 2, 9, 4), "interreflection"), ((0, 2, 9), "transfer")],
)
def test_wrong_shapes_are_value_errors(tmp_path, shape, kind):
    with pytest.raises(ValueError):
        T.write_sh_texture(tmp_path / "x.exr", np.zeros(shape, np.float32), bands=3, kind=kind)


def test_non_finite_data_is_refused(tmp_path):
    data = np.zeros((2, 2, 4), np.float32)
    data[0, 1, 2] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        T.write_sh_texture(tmp_path / "x.exr", data, bands=2, precision="float")


# -- bad files -----------------------------------------------------------------


def test_missing_and_unreadable_files_are_prt_errors(tmp_path):
    with pytest.raises(PrtError, match="does not exist"):
        T.read_sh_texture(tmp_path / "none.exr")
    (tmp_path / "junk.exr").write_bytes(b"not an exr at all")
    with pytest.raises(PrtError, match="cannot read"):
        T.read_sh_texture(tmp_path / "junk.exr")


def _plain_exr(path, names, bands=None, kind=None):
    spec = oiio.ImageSpec(2, 2, len(names), "float")
    spec.channelnames = tuple(names)
    if bands is not None:
        spec.attribute("prt:bands", bands)
    if kind is not None:
        spec.attribute("prt:kind", kind)
    out = oiio.ImageOutput.create(str(path))
    out.open(str(path), spec)
    out.write_image(np.zeros((2, 2, len(names)), np.float32))
    out.close()


def test_wrong_channels_and_headers_are_prt_errors(tmp_path, rng):
    _plain_exr(tmp_path / "rgb.exr", ["R", "G", "B"])
    with pytest.raises(PrtError, match="not a prtusd SH texture"):
        T.read_sh_texture(tmp_path / "rgb.exr")
    _plain_exr(tmp_path / "short.exr", T.channel_names(5)[:24], bands=5, kind="transfer")
    with pytest.raises(PrtError, match="lacks 1 of the 25 channels.*sh24"):
        T.read_sh_texture(tmp_path / "short.exr")
    T.write_sh_texture(tmp_path / "ok.exr", rng.normal(size=(2, 2, 9)), bands=3)
    with pytest.raises(PrtError, match="3 bands, expected 5"):
        T.read_sh_texture(tmp_path / "ok.exr", expect_bands=5)
    with pytest.raises(PrtError, match="expected interreflection"):
        T.read_sh_texture(tmp_path / "ok.exr", expect_kind="interreflection")


def test_unwritable_destination_is_a_prt_error(tmp_path):
    (tmp_path / "file").write_text("a file, not a folder")
    with pytest.raises(PrtError):
        T.write_sh_texture(tmp_path / "file" / "t.exr", np.zeros((2, 2, 1), np.float32), bands=1)


def test_failed_write_leaves_no_file(tmp_path, monkeypatch):
    real = T.write_sh_texture_to

    def half_then_fail(path, *args, **kwargs):
        real(path, *args, **kwargs)
        assert os.path.exists(path) and not (tmp_path / "t.exr").exists()
        raise RuntimeError("disk full")

    monkeypatch.setattr(T, "write_sh_texture_to", half_then_fail)
    with pytest.raises(RuntimeError):
        T.write_sh_texture(tmp_path / "t.exr", np.zeros((2, 2, 1), np.float32), bands=1)
    assert os.listdir(tmp_path) == []


# -- sizes ---------------------------------------------------------------------


def test_texture_and_file_bytes(tmp_path, rng):
    # The paper's figure: a 1024² fp32 texture with 25 coefficients is 100 MiB.
    assert T.texture_bytes(1024, 1024, 25, "float") == 100 * 2**20
    assert T.texture_bytes(1024, 1024, 25, "half") == 50 * 2**20
    path = T.write_sh_texture(tmp_path / "t.exr", rng.normal(size=(8, 4, 9)), bands=3)
    tex = T.read_sh_texture(path)
    assert tex.texture_bytes == 8 * 4 * 9 * 2
    assert T.file_bytes(path) == path.stat().st_size > 0
    with pytest.raises(PrtError):
        T.file_bytes(tmp_path / "none.exr")
