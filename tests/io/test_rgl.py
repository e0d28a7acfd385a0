"""RGL .bsdf: the tensor-file container (layout, dtype codes, round trips, bad files), the VNDF warp (inverse of
its sampler, the identity for a flat density), and evaluation against analytic BRDFs written into files."""

import struct

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from gamut.io.brdf_zarr import FormatError
from gamut.io.rgl import (
    _Warp2D,
    ggx_ndf,
    ggx_projected_area,
    read_rgl_bsdf,
    write_rgl_bsdf,
)
from gamut.io.tensor_file import TENSOR_DTYPES, read_tensor_file, write_tensor_file

KD = np.array([0.6, 0.4, 0.2])
F0 = np.array([0.9, 0.6, 0.3])
ALPHA = 0.5


def lambert(wi, wo):
    return np.tile(KD / np.pi, (len(wi), 1))


def ggx_brdf(wi, wo):
    """Microfacet BRDF F D G2 / (4 cos_i cos_o), GGX with Smith's height-uncorrelated G2, constant Fresnel."""
    h = (wi + wo) / np.linalg.norm(wi + wo, axis=-1, keepdims=True)

    def smith_lambda(c):
        return 0.5 * (np.sqrt(1 + ALPHA**2 * (1 - c * c) / (c * c)) - 1)

    g2 = 1 / (1 + smith_lambda(wi[:, 2]) + smith_lambda(wo[:, 2]))
    d = ALPHA**2 / (np.pi * (h[:, 2] ** 2 * (ALPHA**2 - 1) + 1) ** 2)
    return (d * g2 / (4 * wi[:, 2] * wo[:, 2]))[:, None] * F0


def directions(theta, phi):
    return np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta)], axis=-1)


def random_pairs(rng, n, max_deg=70.0):
    wi = directions(np.radians(rng.uniform(0, max_deg, n)), rng.uniform(-np.pi, np.pi, n))
    wo = directions(np.radians(rng.uniform(0, max_deg, n)), rng.uniform(-np.pi, np.pi, n))
    return wi, wo


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("rgl")
    return {
        "lambert": write_rgl_bsdf(d / "lambert.bsdf", lambert, alpha=ALPHA),
        "ggx": write_rgl_bsdf(d / "ggx.bsdf", ggx_brdf, alpha=ALPHA),
        "aniso": write_rgl_bsdf(d / "aniso.bsdf", lambert, alpha=ALPHA, n_phi_i=17, theta_i=np.radians(np.arange(0, 81, 10))),
    }


# --- tensor files --------------------------------------------------------------------------------------------------

def parse_header(data):
    """The field table of a tensor file, parsed independently with struct (DESIGN section 10)."""
    assert data[:12] == b"tensor_file\x00"
    version, (count,) = (data[12], data[13]), struct.unpack_from("<I", data, 14)
    pos, fields = 18, {}
    for _ in range(count):
        (n,) = struct.unpack_from("<H", data, pos)
        name = data[pos + 2:pos + 2 + n].decode()
        rank, code, offset = struct.unpack_from("<HBQ", data, pos + 2 + n)
        shape = struct.unpack_from(f"<{rank}Q", data, pos + 13 + n)
        pos += 13 + n + 8 * rank
        fields[name] = (code, offset, shape)
    return version, fields


def test_tensor_file_layout_and_mitsuba_dtype_codes(tmp_path):
    a = np.arange(6, dtype=np.float32).reshape(2, 3)
    path = write_tensor_file(tmp_path / "t.tensor", {"a": a, "flag": np.array([1], np.uint8), "x": np.array([2.5])})
    data = path.read_bytes()
    version, fields = parse_header(data)
    assert version == (1, 0)
    assert fields["a"][0] == 10 and fields["flag"][0] == 1 and fields["x"][0] == 11  # float32, uint8, float64
    assert fields["a"][2] == (2, 3)
    _, offset, _ = fields["a"]
    assert np.array_equal(np.frombuffer(data, "<f4", count=6, offset=offset).reshape(2, 3), a)
    assert [TENSOR_DTYPES[c].name for c in range(1, 12)] == [
        "uint8", "int8", "uint16", "int16", "uint32", "int32", "uint64", "int64", "float16", "float32", "float64"]


field_arrays = st.sampled_from(list(TENSOR_DTYPES.values())).flatmap(
    lambda dt: hnp.arrays(dt, hnp.array_shapes(min_dims=0, max_dims=4, min_side=0, max_side=5)))


@settings(max_examples=60, deadline=None)
@given(st.dictionaries(st.text(min_size=1, max_size=12), field_arrays, max_size=5))
def test_tensor_file_round_trip(tmp_path_factory, fields):
    path = write_tensor_file(tmp_path_factory.mktemp("rt") / "t.tensor", fields)
    back = read_tensor_file(path)
    assert list(back) == list(fields)
    for k, v in fields.items():
        assert back[k].dtype == v.dtype and back[k].shape == v.shape
        assert np.array_equal(back[k], v, equal_nan=v.dtype.kind == "f")


def test_tensor_file_errors(tmp_path):
    good = write_tensor_file(tmp_path / "g.tensor", {"a": np.arange(10.0)}).read_bytes()
    cases = {
        "magic": (b"tensor_fila\x00" + good[12:], "magic"),
        "version": (good[:13] + b"\x01" + good[14:], "version"),
        "truncated": (good[:-8], "truncated"),
        "header": (good[:30], "truncated"),
        "tiny": (good[:10], "too short"),
    }
    assert parse_header(good)[1]["a"][0] == 11
    code_at = 18 + 2 + 1 + 2  # u16 name length, name "a", u16 rank, then the dtype code
    assert good[code_at] == 11
    cases["dtype"] = (good[:code_at] + b"\x0c" + good[code_at + 1:], "dtype code 12")
    for name, (data, message) in cases.items():
        (tmp_path / name).write_bytes(data)
        with pytest.raises(FormatError, match=message):
            read_tensor_file(tmp_path / name)


# --- the warp ------------------------------------------------------------------------------------------------------

@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_warp_invert_is_the_inverse_of_sample(seed):
    rng = np.random.default_rng(seed)
    data = rng.uniform(0.05, 1.0, (3, 4, 7, 9))
    warp = _Warp2D(data, [np.array([-1.0, 0.0, 2.0]), np.linspace(0, 1.5, 4)], warp=True)
    s = rng.uniform(0, 1, (64, 2))
    params = [rng.uniform(-1.5, 2.5, 64), rng.uniform(-0.2, 1.7, 64)]  # includes out-of-range (clamped) params
    assert np.allclose(warp.invert(warp.sample(s, params), params), s, atol=1e-9)


def test_warp_of_a_flat_density_is_the_identity_and_densities_integrate_to_one():
    u = np.random.default_rng(0).uniform(0, 1, (100, 2))
    flat = _Warp2D(np.full((5, 6), 3.0), warp=True)
    assert np.allclose(flat.invert(u), u) and np.allclose(flat.eval(u), 1.0)
    ramp = _Warp2D(np.add.outer(np.linspace(1, 2, 5), np.linspace(0, 3, 6)), warp=True)
    g = (np.arange(400) + 0.5) / 400
    grid = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    assert ramp.eval(grid).mean() == pytest.approx(1.0, rel=1e-9)  # midpoint rule is exact for a bilinear density


# --- materials -------------------------------------------------------------------------------------------------------

def test_ggx_parameterisation_is_normalised():
    # integral D(m) cos theta_m dm = 1 and sigma(normal) = 1, sigma(grazing) = alpha / 2
    t = (np.arange(20000) + 0.5) / 20000 * np.pi / 2
    integral = np.sum(ggx_ndf(np.cos(t), ALPHA) * np.cos(t) * np.sin(t)) * 2 * np.pi * (np.pi / 2 / 20000)
    assert integral == pytest.approx(1.0, rel=1e-6)
    assert ggx_projected_area(1.0, ALPHA) == pytest.approx(1.0) and ggx_projected_area(0.0, ALPHA) == pytest.approx(ALPHA / 2)


def test_file_has_the_fields_mitsuba_requires(files):
    t = read_tensor_file(files["ggx"])
    assert set(t) == {"theta_i", "phi_i", "ndf", "sigma", "vndf", "luminance", "rgb", "jacobian", "description"}
    assert all(t[k].dtype == np.float32 for k in ("theta_i", "phi_i", "ndf", "sigma", "vndf", "luminance", "rgb"))
    assert t["jacobian"].dtype == np.uint8 and t["jacobian"].tolist() == [1]
    n_phi, n_theta = len(t["phi_i"]), len(t["theta_i"])
    assert t["vndf"].shape[:2] == (n_phi, n_theta) and t["rgb"].shape[:3] == (n_phi, n_theta, 3)
    assert t["rgb"].shape[3] == t["rgb"].shape[4] and t["luminance"].shape == t["rgb"][:, :, 0].shape


def test_values_at_the_grid_vertices_are_exact(files):
    """At a tabulated theta_i and a vertex of the warped grid nothing is interpolated: f comes back to float32."""
    b = read_rgl_bsdf(files["ggx"])
    n = b.rgb.shape[-1]
    g = np.linspace(0, 1, n)[1:-1]
    s = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    for theta in b.theta_i[[1, 6, 12]]:
        params = [np.zeros(len(s)), np.full(len(s), theta)]
        u_m = b._vndf_warp.sample(s, params)
        m = directions(np.square(u_m[:, 0]) * np.pi / 2, (2 * u_m[:, 1] - 1) * np.pi)
        wi = np.broadcast_to(directions(theta, 0.0), m.shape)
        wo = 2 * np.sum(wi * m, -1, keepdims=True) * m - wi
        up = wo[:, 2] > 0.05
        assert up.sum() > 100
        assert np.allclose(b.evaluate(wi[up], wo[up]), ggx_brdf(wi[up], wo[up]), rtol=2e-5)


def test_ggx_lobe_between_vertices(files):
    """Own-NDF parameterisation: the stored R = F G2 / G1 is smooth, so interpolation is accurate everywhere.

    Tolerance: a 32 x 32 warped grid and 5-degree theta_i steps give at most 2.7 % (0.6 % for 99 % of pairs)
    for theta <= 70 degrees; we allow 4 % and 1 %.
    """
    b = read_rgl_bsdf(files["ggx"])
    wi, wo = random_pairs(np.random.default_rng(1), 4000)
    rel = np.abs(b.evaluate(wi, wo) / ggx_brdf(wi, wo) - 1)
    assert rel.max() < 0.04 and np.quantile(rel, 0.99) < 0.01


def test_lambert_between_vertices(files):
    """Lambert kd/pi through a GGX (alpha 0.5) parameterisation: R = kd/pi cos_o 4 sigma / D(m) varies like 1/D.

    Near the specular configuration (half vector within 10 degrees of the normal) the VNDF CDF goes like
    u^4, so the first column of the 32 x 32 warped grid spans theta_m up to about 6 degrees and linear
    interpolation errs by up to 12 %; elsewhere by at most 2.5 % (theta <= 70 degrees).
    """
    b = read_rgl_bsdf(files["lambert"])
    wi, wo = random_pairs(np.random.default_rng(2), 4000)
    rel = np.abs(b.evaluate(wi, wo) / (KD / np.pi) - 1).max(axis=1)
    h = (wi + wo) / np.linalg.norm(wi + wo, axis=-1, keepdims=True)
    off_specular = h[:, 2] < np.cos(np.radians(10))
    assert rel[off_specular].max() < 0.03 and rel.max() < 0.15 and np.quantile(rel, 0.99) < 0.02
    assert np.allclose(b.luminance(wi, wo)[off_specular], KD @ [0.2126, 0.7152, 0.0722] / np.pi, rtol=0.03)


def test_anisotropic_file(files):
    b = read_rgl_bsdf(files["aniso"])
    assert not b.isotropic and b.reduction == 1
    wi, wo = random_pairs(np.random.default_rng(3), 2000, max_deg=60)
    h = (wi + wo) / np.linalg.norm(wi + wo, axis=-1, keepdims=True)
    off_specular = h[:, 2] < np.cos(np.radians(10))
    rel = np.abs(b.evaluate(wi, wo) / (KD / np.pi) - 1)[off_specular]
    # anisotropic tables are in absolute phi_m, interpolated linearly between phi_i slices: the error is
    # quadratic in the phi_i step (14 % at 45 degrees, 3.9 % at the 22.5 degrees written here)
    assert rel.max() < 0.05


def test_reciprocity_within_the_interpolation_error(files):
    # the tables are indexed by wi, so evaluate(wo, wi) reads other slices: each is within 4 % of f (above)
    b = read_rgl_bsdf(files["ggx"])
    wi, wo = random_pairs(np.random.default_rng(4), 2000)
    assert np.allclose(b.evaluate(wi, wo), b.evaluate(wo, wi), rtol=0.08)


@settings(max_examples=50, deadline=None)
@given(st.floats(0.0, 1.3), st.floats(0.0, 1.3), st.floats(-np.pi, np.pi), st.floats(-np.pi, np.pi))
def test_isotropic_file_depends_on_the_relative_azimuth_only(files, t_i, t_o, phi, rotation):
    b = read_rgl_bsdf(files["ggx"])
    wi, wo = directions(np.array([t_i]), np.array([0.0])), directions(np.array([t_o]), np.array([phi]))
    c, s = np.cos(rotation), np.sin(rotation)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    assert np.allclose(b.evaluate(wi, wo), b.evaluate(wi @ rot.T, wo @ rot.T), rtol=1e-6, atol=1e-9)


def test_zero_below_the_horizon(files):
    b = read_rgl_bsdf(files["lambert"])
    wi, wo = random_pairs(np.random.default_rng(5), 200)
    below = wo * [1, 1, -1]
    assert np.all(b.evaluate(wi, below) == 0) and np.all(b.evaluate(below, wi) == 0)
    assert np.all(b.evaluate(wi, wo) > 0)


def test_bad_materials(tmp_path, files):
    t = read_tensor_file(files["lambert"])
    spectral = {k: v for k, v in t.items() if k != "rgb"}
    spectral |= {"spectra": t["rgb"], "wavelengths": np.array([450, 550, 650], np.float32)}
    write_tensor_file(tmp_path / "spec.bsdf", spectral)
    with pytest.raises(FormatError, match="spectral"):
        read_rgl_bsdf(tmp_path / "spec.bsdf")
    write_tensor_file(tmp_path / "nondf.bsdf", {k: v for k, v in t.items() if k != "ndf"})
    with pytest.raises(FormatError, match="lacks the field"):
        read_rgl_bsdf(tmp_path / "nondf.bsdf")
    write_tensor_file(tmp_path / "shape.bsdf", t | {"luminance": t["luminance"][:, :, :-1]})
    with pytest.raises(FormatError, match="luminance has shape"):
        read_rgl_bsdf(tmp_path / "shape.bsdf")


@pytest.mark.parametrize(("n_keep", "reduction"), [(9, 2), (5, 4)])
def test_symmetry_reduction(tmp_path, files, n_keep, reduction):
    """phi_i spanning pi (half turn) or pi/2 (two mirrors): pairs are folded as Mitsuba does, so symmetric images agree."""
    t = read_tensor_file(files["aniso"])  # phi_i from -pi to pi in 22.5-degree steps
    cut = t | {"phi_i": t["phi_i"][:n_keep], "vndf": t["vndf"][:n_keep], "rgb": t["rgb"][:n_keep],
               "luminance": t["luminance"][:n_keep]}
    b = read_rgl_bsdf(write_tensor_file(tmp_path / "cut.bsdf", cut))
    assert b.reduction == reduction
    wi, wo = random_pairs(np.random.default_rng(6), 500, max_deg=60)
    images = [np.diag([-1.0, -1.0, 1.0])] if reduction == 2 else [np.diag([-1.0, 1.0, 1.0]), np.diag([1.0, -1.0, 1.0])]
    for r in images:
        assert np.allclose(b.evaluate(wi, wo), b.evaluate(wi @ r, wo @ r), rtol=1e-12)
    h = (wi + wo) / np.linalg.norm(wi + wo, axis=-1, keepdims=True)
    off_specular = h[:, 2] < np.cos(np.radians(10))
    assert np.allclose(b.evaluate(wi, wo)[off_specular], KD / np.pi, rtol=0.05)  # Lambert has every symmetry
