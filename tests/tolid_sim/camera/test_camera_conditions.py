"""Camera images under conditions (tolid_sim.camera.conditions): Koschmieder fog at the LiDAR's visibility,
Gunn-Marshall snowflakes projected, occluded and counted, depth-aware exposure blur, the clean path."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tolid_sim import geometry
from tolid_sim.camera import conditions as cc
from tolid_sim.camera.renderer import CameraFrame
from tolid_sim.conditions.registry import CONDITIONS, ConditionRef, ConditionSet
from tolid_sim.errors import UserError

W, H = 80, 60
K = geometry.intrinsic_matrix(100.0, 100.0, 37.0, 31.0)  # principal point off-centre on purpose


def _frame(
    rgb: np.ndarray, depth: np.ndarray, T: np.ndarray | None = None, K_: np.ndarray = K
) -> CameraFrame:
    h, w = depth.shape
    T = np.eye(4) if T is None else T
    return CameraFrame("cam", 0.0, K_, T, (w, h), rgb=rgb, depth=depth.astype(np.float32))


def _step(h: int = H, w: int = W) -> np.ndarray:
    """Black left half, white right half (sRGB 0 / 255: linear 0 / 1)."""
    rgb = np.zeros((h, w, 3), np.uint8)
    rgb[:, w // 2 :] = 255
    return rgb


def _ray_norm() -> np.ndarray:
    return np.linalg.norm(geometry.pixel_rays(K, (W, H)), axis=-1)


def _snowfall(points: np.ndarray, diameters: np.ndarray, fall_m: float = 0.0) -> cc.Snowfall:
    """Given flakes with no haze (a model of zero extinction) in a 50 m ball about the origin."""
    model = cc.SnowModel(density_per_m3=1.0, mean_diameter_m=1e-3, haze_per_m=0.0, fall_m=fall_m)
    return cc.Snowfall(np.asarray(points, float), np.asarray(diameters, float), np.zeros(3), 50.0, model)


# --- fog ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("severity", [1, 2, 3])
def test_fog_contrast_at_the_lidars_visibility_is_five_percent(severity: int) -> None:
    params = CONDITIONS["fog"].params[severity - 1]
    alpha, mor = params["extinction_per_m"], params["visibility_m"]
    depth = mor / _ray_norm()  # every pixel's surface at the MOR along its own (oblique) ray
    fx = cc.CameraEffects(fog_alpha=alpha)
    out = fx.apply_linear(_frame(_step(), depth))
    contrast = out[:, W // 2 :].mean(axis=(0, 1)) - out[:, : W // 2].mean(axis=(0, 1))
    np.testing.assert_allclose(contrast, 0.05, atol=1e-3)  # clear contrast is 1 (linear 1 - 0)
    # per pixel too: white pixels at A + 0.05 (1 - A)
    np.testing.assert_allclose(
        out[:, W // 2 :], cc.AIRLIGHT_LINEAR + 0.05 * (1 - cc.AIRLIGHT_LINEAR), atol=1e-3
    )


def test_fog_sky_is_airlight_and_half_visibility_follows_koschmieder() -> None:
    alpha = CONDITIONS["fog"].params[1]["extinction_per_m"]
    depth = np.full((H, W), 10.0)
    depth[:20] = 0.0  # the top rows hit nothing: sky
    fx = cc.CameraEffects(fog_alpha=alpha)
    frame = _frame(_step(), depth)
    lin = fx.apply_linear(frame)
    np.testing.assert_allclose(lin[:20], cc.AIRLIGHT_LINEAR, atol=1e-6)
    t = np.exp(-alpha * 10.0 * _ray_norm()[20:])
    np.testing.assert_allclose(
        lin[20:, W // 2 :, 0], t[:, W // 2 :] + cc.AIRLIGHT_LINEAR * (1 - t[:, W // 2 :]), atol=1e-5
    )
    out = fx.apply(frame)
    assert out.dtype == np.uint8 and out.shape == (H, W, 3)
    assert np.all(out[:20] == 216)  # the airlight's sRGB level


def test_srgb_round_trip_is_exact() -> None:
    levels = np.arange(256, dtype=np.uint8).reshape(16, 16, 1).repeat(3, axis=2)
    assert np.array_equal(cc.encode(cc.decode(levels)), levels)


# --- snow -----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("severity", [1, 2, 3])
def test_flake_count_radius_and_sizes_match_the_density(severity: int) -> None:
    model = cc.SnowModel.from_params(CONDITIONS["snow"].params[severity - 1])
    centre = np.array([3.0, -2.0, 1.5])
    snow = cc.sample_snowfall(model, centre, np.random.default_rng(severity))
    R = snow.radius
    expected = model.density_per_m3 * 4 / 3 * math.pi * R**3
    n = len(snow.diameters)
    assert abs(n - expected) < 4 * math.sqrt(expected)  # Poisson count, 4 sigma
    r = np.linalg.norm(snow.positions - centre, axis=1)
    assert r.max() <= R
    inner = np.count_nonzero(r < R / 2) / n  # uniform in volume: 1/8 within half the radius
    assert abs(inner - 1 / 8) < 4 * math.sqrt(1 / 8 * 7 / 8 / n)
    # exponential: mean and sd both the scale, 4 sigma
    assert abs(snow.diameters.mean() - model.mean_diameter_m) < 4 * model.mean_diameter_m / math.sqrt(n)


def test_snow_density_follows_gunn_marshall_at_robo3ds_settings() -> None:
    # Hand values from Robo3D's light particle set, snow/npy/gunn_2.2383844962893775_6.944444444444445e-07_*:
    # S = 0.5 mm/h, v = 2 m/s give the rain-equivalent rate 2.2384 mm/h and the occupancy
    # 0.5 / (3.6e6 * 0.1 * 2) = 6.944e-7; mean diameter 1 / (25.5 * 2.2384^-0.48) cm = 0.5773 mm; number
    # density = occupancy / (pi/6 <D^3>) = occupancy / (pi s^3) ~ 1149 per m^3.
    m = cc.SnowModel.from_params(CONDITIONS["snow"].params[0])
    s = 0.01 / (25.5 * 2.2383844962893775**-0.48)
    assert m.mean_diameter_m == pytest.approx(s, rel=1e-9)
    assert m.density_per_m3 == pytest.approx(6.944444444444445e-07 / (math.pi * s**3), rel=1e-9)
    assert m.density_per_m3 == pytest.approx(1148.7, abs=0.1)
    assert m.haze_per_m == pytest.approx(m.density_per_m3 * math.pi / 4 * 2 * s**2, rel=1e-9)
    assert m.fall_m == pytest.approx(2.0 * cc.EXPOSURE_S)
    models = [cc.SnowModel.from_params(p) for p in CONDITIONS["snow"].params]
    # heavier snow: fewer, larger flakes and more cross-section per volume
    assert models[0].density_per_m3 > models[1].density_per_m3 > models[2].density_per_m3
    assert models[0].haze_per_m < models[1].haze_per_m < models[2].haze_per_m
    with pytest.raises(UserError, match="snow"):
        cc.SnowModel.from_params({"snowfall_rate_mm_h": 0.0, "terminal_velocity_m_s": 1.6})


def test_a_flake_lands_at_its_projected_pixel() -> None:
    T_world_from_cam = geometry.make_transform(geometry.rpy_to_matrix(0.1, -0.2, 0.3), [1.0, 2.0, 0.5])
    p_cam = np.array([[0.31, -0.17, 2.0]])
    p_world = geometry.transform_points(T_world_from_cam, p_cam)
    uv = geometry.project_points(p_cam, K, (W, H)).uv[0]
    for fall in (0.0, 0.02):  # without and with a fall streak (2 cm: 1 px at 2 m and f = 100 px)
        snow = _snowfall(p_world, [0.005], fall_m=fall)
        frame = _frame(np.zeros((H, W, 3), np.uint8), np.zeros((H, W)), T_world_from_cam)
        lin = cc.CameraEffects(snow=snow).apply_linear(frame)[..., 0]
        assert lin.max() > 0
        vv, uu = np.nonzero(lin)
        w = lin[vv, uu]
        centroid = np.array([np.sum(uu * w), np.sum(vv * w)]) / w.sum()
        assert np.all(np.abs(centroid - uv) <= 1.0), (centroid, uv)
        peak = np.unravel_index(np.argmax(lin), lin.shape)
        assert abs(peak[1] - uv[0]) <= 1.0 and abs(peak[0] - uv[1]) <= 1.0
    # the drawn opacity is the flake's area: pi rho_g^2 pixels (rho_g = f D / 2z = 0.125 px), white 0.9
    snow = _snowfall(p_world, [0.005])
    lin = cc.CameraEffects(snow=snow).apply_linear(frame)[..., 0]
    assert lin.sum() == pytest.approx(cc.SNOW_LINEAR * math.pi * 0.125**2, rel=1e-4)


def test_flakes_behind_a_wall_are_not_drawn() -> None:
    rng = np.random.default_rng(5)
    n = 400
    uv = rng.uniform([5, 5], [W - 5, H - 5], (n, 2))
    pts_far = np.column_stack([(uv - K[:2, 2]) / 100.0, np.ones(n)]) * rng.uniform(2.5, 8, n)[:, None]
    pts_near = pts_far / pts_far[:, 2:] * 1.5
    rgb = np.full((H, W, 3), 40, np.uint8)
    wall = np.full((H, W), 2.0)  # a wall 2 m away fills the view
    frame = _frame(rgb, wall)
    behind = cc.CameraEffects(snow=_snowfall(pts_far, np.full(n, 0.01))).apply(frame)
    assert np.array_equal(behind, rgb)
    front = cc.CameraEffects(snow=_snowfall(pts_near, np.full(n, 0.01))).apply(frame)
    assert np.count_nonzero(np.any(front != rgb, axis=-1)) > n // 2


def test_a_flake_in_fog_is_fogged_at_its_own_range() -> None:
    alpha, z = 0.06, 1.0
    snow = _snowfall([[0.0, 0.0, z]], [0.05])  # on the principal ray: range = z; rho_g = f D / 2z = 2.5 px
    frame = _frame(np.zeros((H, W, 3), np.uint8), np.zeros((H, W)))  # sky behind: airlight
    lin = cc.CameraEffects(fog_alpha=alpha, snow=snow).apply_linear(frame)
    t = math.exp(-alpha * z)
    colour = cc.SNOW_LINEAR * t + cc.AIRLIGHT_LINEAR * (1 - t)
    opacity = 2.5**2 / (2.5**2 + (100.0 * cc.APERTURE_M / (2 * z)) ** 2)  # defocus keeps the flake's area
    centre = lin[int(K[1, 2]), int(K[0, 2])]
    np.testing.assert_allclose(
        centre, cc.AIRLIGHT_LINEAR + opacity * (colour - cc.AIRLIGHT_LINEAR), atol=1e-5
    )
    assert lin[0, 0, 0] == pytest.approx(cc.AIRLIGHT_LINEAR, abs=1e-7)  # far from the flake: fog alone


def test_unresolved_flakes_haze_the_path_outside_the_ball() -> None:
    beta = 0.01
    model = cc.SnowModel(density_per_m3=1.0, mean_diameter_m=1e-3, haze_per_m=beta, fall_m=0.0)
    # the ball (radius 3 m) centred 1 m ahead on the optical axis: the principal ray leaves it at 4 m
    snow = cc.Snowfall(np.zeros((0, 3)), np.zeros(0), np.array([0.0, 0.0, 1.0]), 3.0, model)
    u0, v0 = int(K[0, 2]), int(K[1, 2])
    for surface, path in ((0.0, cc.SNOW_DOMAIN_M - 4.0), (10.0, 6.0), (2.0, 0.0)):
        depth = np.full((H, W), surface)
        lin = cc.CameraEffects(snow=snow).apply_linear(_frame(np.zeros((H, W, 3), np.uint8), depth))
        expected = cc.SNOW_LINEAR * (1 - math.exp(-beta * path))  # black scene behind
        assert lin[v0, u0, 0] == pytest.approx(expected, abs=1e-6), surface


def test_heavy_snow_covers_more_of_the_image_than_light() -> None:
    # the ego's front camera, 1.5 m up, looking along +x over open ground (no surface: flakes and haze only)
    T_world_from_cam = geometry.make_transform(geometry.R_BODY_FROM_OPENCV, [1.5, 0.0, 1.5])
    Kc = geometry.intrinsic_matrix(400.0, 400.0, 159.5, 99.5)
    frame = _frame(np.zeros((200, 320, 3), np.uint8), np.zeros((200, 320)), T_world_from_cam, Kc)
    drawn, total = [], []
    for sev in (1, 3):
        fx = cc.prepare_camera_effects(
            ConditionSet((ConditionRef("snow", sev),)), np.eye(4), np.random.default_rng(3)
        )
        assert fx is not None and fx.snow is not None
        flakes = cc.draw_flakes(np.zeros((200, 320, 3), np.float32), frame, frame.depth, fx.snow)
        drawn.append(float(flakes[..., 0].sum()))
        total.append(float(fx.apply_linear(frame)[..., 0].mean()))
    assert drawn[1] > 1.5 * drawn[0] > 0
    assert total[1] > total[0] > 0


# --- motion blur -----------------------------------------------------------------------------------------


@pytest.mark.parametrize(("dx", "z"), [(0.1, 1.0), (0.2, 2.0), (0.06, 0.5), (0.15, 4.0), (0.0, 2.0)])
def test_step_edge_blurs_over_the_predicted_length(dx: float, z: float) -> None:
    frame = _frame(_step(), np.full((H, W), z))
    lin = cc.CameraEffects(shake_world=np.array([dx, 0.0, 0.0])).apply_linear(frame)
    row = lin[H // 2, :, 0]
    predicted = K[0, 0] * dx / z  # f |Delta_perp| / z pixels
    ramp = np.count_nonzero((row > 1e-3) & (row < 1 - 1e-3))
    assert abs(ramp - predicted) <= 1.0, (ramp, predicted)
    if predicted > 2:  # a box blur of a step: a linear ramp of slope 1 / length
        inner = np.diff(row)[(row[:-1] > 0.1) & (row[1:] < 0.9)]
        np.testing.assert_allclose(inner, 1 / predicted, rtol=0.15)
    # the blurred edge stays centred on the sharp one (exposure centred on the nominal pose)
    assert row.sum() == pytest.approx(W - W // 2, abs=0.5)


def test_blur_is_depth_aware_and_leaves_the_sky() -> None:
    depth = np.full((H, W), 2.0)
    depth[: H // 2] = 0.0  # top half is sky
    depth[H // 2 :, :] = 2.0
    depth[-5:] = 1.0  # the bottom rows are nearer: twice the blur
    frame = _frame(_step(), depth)
    lin = cc.CameraEffects(shake_world=np.array([0.1, 0.0, 0.0])).apply_linear(frame)
    assert np.array_equal(lin[: H // 2], cc.decode(_step())[: H // 2])
    ramp = [np.count_nonzero((lin[r, :, 0] > 1e-3) & (lin[r, :, 0] < 1 - 1e-3)) for r in (H - 10, H - 1)]
    assert abs(ramp[0] - 5.0) <= 1 and abs(ramp[1] - 10.0) <= 1  # f dx / z at 2 m and 1 m


def _bilinear_reference(img: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(N, 3) samples of the bilinear interpolant of the (H, W, 3) image at (u, v), edges clamped."""
    h, w = img.shape[:2]
    u, v = np.clip(u, 0, w - 1), np.clip(v, 0, h - 1)
    x0 = np.minimum(np.floor(u).astype(int), w - 2)
    y0 = np.minimum(np.floor(v).astype(int), h - 2)
    fx, fy = (u - x0)[:, None], (v - y0)[:, None]
    top = img[y0, x0] * (1 - fx) + img[y0, x0 + 1] * fx
    bot = img[y0 + 1, x0] * (1 - fx) + img[y0 + 1, x0 + 1] * fx
    return top * (1 - fy) + bot * fy


@pytest.mark.parametrize(
    ("shake", "atol_short"),
    [
        ((0.012, -0.009, 0.0), 1e-5),  # oblique in the image plane: all paths within 2 px, the stencil exact
        ((0.03, 0.02, 0.01), 5e-3),  # along the axis too: paths 0.2-4 px; midpoints off p by |d| dz / 4z
    ],
)
def test_blur_is_the_mean_of_the_bilinear_image_along_each_path(
    shake: tuple[float, float, float], atol_short: float
) -> None:
    rng = np.random.default_rng(8)
    rgb = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)  # texture at every pixel: the hardest case
    depth = rng.uniform(1.0, 20.0, (H, W))
    depth[:6] = 0.0  # sky
    delta = np.array(shake)  # camera frame = world frame
    out = cc.CameraEffects(shake_world=delta).apply_linear(_frame(rgb, depth))
    lin = cc.decode(rgb).astype(np.float64)
    # the reference: 2000 samples of the bilinear image along each pixel's path, its surface point seen
    # from the camera displaced by -Delta/2 to +Delta/2
    vv, uu = np.nonzero(depth > 0)
    z = depth[vv, uu]
    X, Y = (uu - K[0, 2]) / K[0, 0] * z, (vv - K[1, 2]) / K[1, 1] * z

    def seen_from(s: float) -> tuple[np.ndarray, np.ndarray]:
        zz = z - s * delta[2]
        return K[0, 0] * (X - s * delta[0]) / zz + K[0, 2], K[1, 1] * (Y - s * delta[1]) / zz + K[1, 2]

    (ua, va), (ub, vb) = seen_from(-0.5), seen_from(0.5)
    n = 2000
    samples = (np.arange(n) + 0.5) / n
    ref = sum(_bilinear_reference(lin, ua + (ub - ua) * s, va + (vb - va) * s) for s in samples) / n
    short = np.maximum(np.abs(ub - ua), np.abs(vb - va)) <= 2.0
    got = out[vv, uu]
    assert short.any()
    np.testing.assert_allclose(got[short], ref[short], atol=atol_short, rtol=0)
    if (~short).any():  # longer paths: sampled every half pixel of their own length
        np.testing.assert_allclose(got[~short], ref[~short], atol=0.02, rtol=0)
    assert np.array_equal(out[:6], cc.decode(rgb)[:6])  # the sky does not move


def test_zero_shake_gives_the_identical_image() -> None:
    rgb = np.random.default_rng(0).integers(0, 256, (H, W, 3), dtype=np.uint8)
    frame = _frame(rgb, np.random.default_rng(1).uniform(0.5, 50, (H, W)))
    shake = cc.draw_shake({"translation_std_m": 0.0}, np.random.default_rng(2))
    assert np.array_equal(shake, np.zeros(3))
    assert np.array_equal(cc.CameraEffects(shake_world=shake).apply(frame), rgb)


def test_shake_is_drawn_as_the_lidars_jitter() -> None:
    sigma = CONDITIONS["motion_blur"].params[2]["translation_std_m"]
    rng = np.random.default_rng(7)
    d = np.array([cc.draw_shake({"translation_std_m": sigma}, rng) for _ in range(4000)])
    sd = d.std(axis=0)
    # N(0, 0.1 sigma) in x, y and N(0, 0.05 sigma) in z; sd of an sd estimate ~ sd / sqrt(2n)
    np.testing.assert_allclose(sd, [0.1 * sigma, 0.1 * sigma, 0.05 * sigma], rtol=4 / math.sqrt(8000))


# --- the keyframe's effects and the clean path ----------------------------------------------------------


@pytest.mark.parametrize(
    "refs",
    [
        (),
        (ConditionRef("beam_missing", 2),),
        (ConditionRef("wet_ground", 3), ConditionRef("incomplete_echo", 1)),
    ],
)
def test_no_image_condition_gives_none_and_draws_nothing(refs: tuple[ConditionRef, ...]) -> None:
    rng = np.random.default_rng(11)
    before = rng.bit_generator.state
    assert cc.prepare_camera_effects(ConditionSet(refs), np.eye(4), rng) is None
    assert rng.bit_generator.state == before


def test_effects_are_drawn_once_per_keyframe_and_reproducible() -> None:
    cs = ConditionSet((ConditionRef("fog", 2), ConditionRef("snow", 2), ConditionRef("motion_blur", 3)))
    T_world_from_ego = geometry.make_transform(geometry.yaw_matrix(0.7), [10.0, -4.0, 0.2])
    a = cc.prepare_camera_effects(cs, T_world_from_ego, np.random.default_rng(4))
    b = cc.prepare_camera_effects(cs, T_world_from_ego, np.random.default_rng(4))
    assert a is not None and b is not None and a.snow is not None and b.snow is not None
    assert np.array_equal(a.snow.positions, b.snow.positions) and np.array_equal(a.shake_world, b.shake_world)
    assert a.fog_alpha == CONDITIONS["fog"].params[1]["extinction_per_m"]
    np.testing.assert_allclose(a.snow.centre, [10.0, -4.0, 0.2 + cc.BALL_CENTRE_HEIGHT_M])
    # the shake is drawn in the ego frame: its z (0.05 sigma) stays world z under a yaw
    depth = np.full((H, W), 6.0)
    depth[:10] = 0.0
    frame = _frame(_step(), depth, geometry.make_transform(geometry.R_BODY_FROM_OPENCV, [10.0, -4.0, 1.7]))
    out = a.apply(frame)
    assert out.shape == (H, W, 3) and out.dtype == np.uint8
    assert np.array_equal(out, b.apply(frame))


def test_a_frame_without_depth_is_a_user_error() -> None:
    frame = CameraFrame("CAM_FRONT", 0.0, K, np.eye(4), (W, H), rgb=_step())
    with pytest.raises(UserError, match="CAM_FRONT.*depth"):
        cc.CameraEffects(fog_alpha=0.03).apply(frame)
