import numpy as np
import pytest

from modi.errors import ModiError, SkeletonError
from modi.latent import attributes as A

REST = {  # character faces +Z, its left is +X, Y up, metres
    "joint_Root": (0, 0, 0), "Hips": (0, 1.0, 0), "Spine": (0, 1.15, 0),
    "Chest": (0, 1.35, 0), "Neck": (0, 1.55, 0), "Head": (0, 1.7, 0),
    "Shoulder_L": (0.05, 1.5, 0), "UpperArm_L": (0.18, 1.5, 0),
    "LowerArm_L": (0.18, 1.22, 0), "Hand_L": (0.18, 0.96, 0),
    "Shoulder_R": (-0.05, 1.5, 0), "UpperArm_R": (-0.18, 1.5, 0),
    "LowerArm_R": (-0.18, 1.22, 0), "Hand_R": (-0.18, 0.96, 0),
    "UpperLeg_L": (0.1, 0.95, 0), "LowerLeg_L": (0.1, 0.5, 0),
    "Foot_L": (0.1, 0.08, 0), "Toes_L": (0.1, 0.0, 0.12),
    "UpperLeg_R": (-0.1, 0.95, 0), "LowerLeg_R": (-0.1, 0.5, 0),
    "Foot_R": (-0.1, 0.08, 0), "Toes_R": (-0.1, 0.0, 0.12),
}
NAMES = list(REST)
IX = {n: i for i, n in enumerate(NAMES)}
T = 64
FPS = 30.0


def still(t=T):
    return np.broadcast_to(np.array(list(REST.values()), float), (1, t, len(NAMES), 3)).copy()


def set_right_arm(j, theta, elbow_bend=0.0):
    """Abduct the right arm sideways to elevation theta(t) (0 = down); bend the elbow."""
    theta = np.broadcast_to(theta, j.shape[1])
    sh = j[0, :, IX["UpperArm_R"]]
    d1 = np.stack([-np.sin(theta), -np.cos(theta), np.zeros_like(theta)], -1)
    d2 = np.stack([-np.sin(theta + elbow_bend), -np.cos(theta + elbow_bend),
                   np.zeros_like(theta)], -1)
    j[0, :, IX["LowerArm_R"]] = sh + 0.28 * d1
    j[0, :, IX["Hand_R"]] = j[0, :, IX["LowerArm_R"]] + 0.26 * d2
    return j


def rot(j, axis, ang):
    """Rotate every frame's positions by ang(t) (radians) about a world axis through 0."""
    ang = np.broadcast_to(ang, j.shape[1])[None, :, None]
    c, s = np.cos(ang), np.sin(ang)
    x, y, z = j[..., 0], j[..., 1], j[..., 2]
    if axis == "y":
        return np.stack([x * c + z * s, y, -x * s + z * c], -1)
    if axis == "x":
        return np.stack([x, y * c - z * s, y * s + z * c], -1)
    return np.stack([x * c - y * s, x * s + y * c, z], -1)


def test_roles_project_and_mixamo_names():
    r = A.JointRoles.from_names(NAMES)
    assert r["hips"] == IX["Hips"] and r["r_upper_arm"] == IX["UpperArm_R"]
    assert r["r_clavicle"] == IX["Shoulder_R"] and r["l_toe"] == IX["Toes_L"]
    mixamo = ["Hips", "Spine", "Spine1", "Spine2", "Neck", "Head", "LeftShoulder", "LeftArm",
              "LeftForeArm", "LeftHand", "RightShoulder", "RightArm", "RightForeArm",
              "RightHand", "LeftUpLeg", "LeftLeg", "LeftFoot", "LeftToeBase", "RightUpLeg",
              "RightLeg", "RightFoot", "RightToeBase"]
    m = A.JointRoles.from_names(["mixamorig:" + n for n in mixamo])
    assert m["r_upper_arm"] == mixamo.index("RightArm")
    assert m["r_clavicle"] == mixamo.index("RightShoulder")
    assert m["r_forearm"] == mixamo.index("RightForeArm")
    assert m["l_lower_leg"] == mixamo.index("LeftLeg")
    assert m["l_upper_leg"] == mixamo.index("LeftUpLeg")
    assert m["chest"] == mixamo.index("Spine2")


def test_missing_joints_raise_naming_roles():
    names = [n for n in NAMES if n not in ("Head", "Hand_R")]
    with pytest.raises(SkeletonError) as e:
        A.JointRoles.from_names(names)
    assert "head" in str(e.value) and "r_hand" in str(e.value)
    with pytest.raises(SkeletonError):
        A.score_attributes("root_speed", still(), NAMES[:-1])


def test_gradual_arm_lift():
    up = set_right_arm(still(), np.linspace(0, np.radians(150), T))
    down = set_right_arm(still(), np.linspace(np.radians(150), 0, T))
    wave = set_right_arm(still(), 0.8 + 0.6 * np.sin(np.linspace(0, 6 * np.pi, T)))
    s = A.gradual_right_arm_lift(np.concatenate([up, down, still(), wave]), NAMES)
    assert s.shape == (4,)
    assert s[0] > 0.95 and s[1] < 0.05 and s[2] < 0.1
    assert 0.2 < s[3] < 0.8
    assert A.score_attributes("r_hand_lift_up", up, NAMES)[0] == s[0]


def test_elbow_and_wrist():
    straight = set_right_arm(still(), 0.0)
    bent = set_right_arm(still(), 0.0, elbow_bend=np.pi / 2)
    raised = set_right_arm(still(), np.pi)
    e = A.right_elbow_angle(np.concatenate([straight, bent]), NAMES)
    assert e[0] == pytest.approx(180.0, abs=1e-3) and e[1] == pytest.approx(90.0, abs=1e-3)
    w = A.right_wrist_verticality(np.concatenate([straight, raised, bent]), NAMES)
    assert w == pytest.approx([-1.0, 1.0, 0.0], abs=1e-6)


def test_body_verticality():
    stand = still()
    lying = rot(still(), "x", -np.pi / 2)
    hand = rot(still(), "z", np.pi)
    v = A.body_verticality(np.concatenate([stand, lying, hand]), NAMES)
    assert v[0] > 0.9 and abs(v[1]) < 0.05 and v[2] < -0.9
    assert np.all(np.abs(v) <= 1.0)


def test_root_speed_and_turning():
    t = np.arange(T) / FPS
    walk = still()
    walk[..., 0] += 1.2 * t[None, :, None]
    walk[..., 2] += 0.5 * t[None, :, None]
    assert A.root_speed(walk, NAMES)[0] == pytest.approx(1.3)
    assert A.root_speed(still(), NAMES)[0] == 0.0
    turn = rot(still(), "y", np.radians(90.0) * t)              # 90 deg/s to the left
    assert A.turning_rate(turn, NAMES, signed=True)[0] == pytest.approx(90.0)
    right = rot(still(), "y", np.radians(-400.0) * t)           # > 180 deg per clip: unwrap
    assert A.turning_rate(right, NAMES, signed=True)[0] == pytest.approx(-400.0)
    assert A.turning_rate(right, NAMES)[0] == pytest.approx(400.0)
    assert A.turning_rate(walk, NAMES)[0] == pytest.approx(0.0, abs=1e-9)


def test_jump_and_airtime():
    j = still()
    lift = np.zeros(T)
    k = np.arange(20, 40)
    lift[k] = 0.4 * np.sin(np.pi * (k - 19) / 21)               # 20 airborne frames
    j[..., 1] += lift[None, :, None]
    assert A.jump_height(j, NAMES)[0] == pytest.approx(lift.max())
    assert A.airtime(j, NAMES)[0] == pytest.approx((lift > 0.05).mean())
    assert A.jump_height(still(), NAMES)[0] == 0.0 and A.airtime(still(), NAMES)[0] == 0.0


def _crouch(j, drop):
    """Lower hips + upper body by drop(t), feet fixed; knees by 2-bone IK (bend forward)."""
    upper = [n for n in NAMES if not any(s in n for s in ("Leg", "Foot", "Toes", "Root"))]
    drop = np.broadcast_to(drop, j.shape[1])
    for n in upper + ["UpperLeg_L", "UpperLeg_R"]:
        j[0, :, IX[n], 1] -= drop
    for s in "LR":
        hip, ank = j[0, :, IX[f"UpperLeg_{s}"]], j[0, :, IX[f"Foot_{s}"]]
        d = hip[:, 1] - ank[:, 1]
        y1 = (0.45 ** 2 - 0.42 ** 2 + d ** 2) / (2 * d)
        j[0, :, IX[f"LowerLeg_{s}"], 1] = hip[:, 1] - y1
        j[0, :, IX[f"LowerLeg_{s}"], 2] = np.sqrt(0.45 ** 2 - y1 ** 2)
    return j


def test_crouch_depth():
    assert A.crouch_depth(still(), NAMES)[0] == pytest.approx(0.0, abs=1e-9)
    drop = np.zeros(T); drop[20:40] = 0.3
    c = A.crouch_depth(_crouch(still(), drop), NAMES)[0]
    assert c == pytest.approx(0.3 / 0.92, abs=1e-3)


def test_hand_height():
    h = A.hand_height(np.concatenate([still(), set_right_arm(still(), np.pi)]), NAMES)
    assert h[0] < -0.3 and h[1] > 0.1


def test_foot_contact_ratio():
    c = np.zeros((1, T, 2)); c[0, :16, 0] = 1; c[0, 8:24, 1] = 0.9
    assert A.foot_contact_ratio(still(), NAMES, contacts=c)[0] == pytest.approx(24 / T)
    assert A.foot_contact_ratio(still(), NAMES)[0] == 1.0
    run = still(); run[..., 2] += 2.0 * (np.arange(T) / FPS)[None, :, None]
    assert A.foot_contact_ratio(run, NAMES)[0] == pytest.approx(2 / T)
    with pytest.raises(ModiError):
        A.foot_contact_ratio(still(), NAMES, contacts=np.zeros((1, T - 1, 2)))


def test_left_right_asymmetry():
    assert A.left_right_asymmetry(still(), NAMES)[0] == 0.0
    one = set_right_arm(still(), np.linspace(0, np.pi, T))
    assert A.left_right_asymmetry(one, NAMES)[0] > 0.9
    both = set_right_arm(still(), np.linspace(0, np.pi, T))
    mirror = both[0, :, [IX["LowerArm_R"], IX["Hand_R"]]].copy()
    mirror[..., 0] *= -1
    both[0, :, [IX["LowerArm_L"], IX["Hand_L"]]] = mirror
    assert A.left_right_asymmetry(both, NAMES)[0] < 1e-6


def test_registry_and_batch_shapes():
    rng = np.random.default_rng(0)
    j = still() + 0.01 * rng.standard_normal((3, T, len(NAMES), 3))
    for name in A.ATTRIBUTES:
        s = A.score_attributes(name, j, NAMES)
        assert s.shape == (3,) and s.dtype == np.float64 and np.all(np.isfinite(s)), name
    assert A.score_attributes("root_speed", j[0], NAMES).shape == (1,)
    with pytest.raises(ModiError):
        A.score_attributes("nope", j, NAMES)



def test_soft_arm_lift_twin_tracks_the_count():
    """The smooth twin of the gradual arm lift equals the rise count as τ -> 0 (still windows count
    as not rising in both), lies strictly inside (0, 1) for a wide τ, and has gradients."""
    import torch

    from modi.latent.gradient_direction import soft_gradual_right_arm_lift

    theta = np.r_[np.linspace(0, np.radians(150), T // 2), np.full(T // 2, np.radians(150))]  # lift, then hold
    wave = 0.8 + 0.6 * np.sin(np.linspace(0, 6 * np.pi, T))
    j = np.concatenate([set_right_arm(still(), theta), set_right_arm(still(), wave), still()])
    roles = A.JointRoles.from_names(NAMES)
    exact = A.gradual_right_arm_lift(j, roles)
    assert 0.3 < exact[0] < 0.7 and exact[2] == 0.0
    x = torch.as_tensor(j).requires_grad_(True)
    np.testing.assert_allclose(soft_gradual_right_arm_lift(x, roles, tau=1e-6).detach().numpy(), exact, atol=1e-9)
    wide = soft_gradual_right_arm_lift(x, roles, tau=1.0)
    assert ((wide > 0) & (wide < 1)).all()
    wide.sum().backward()
    assert torch.isfinite(x.grad).all() and x.grad[0].abs().sum() > 0
