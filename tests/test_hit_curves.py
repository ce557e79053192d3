"""The pre-closure contact experiment: the finger-overlap geometry by hand, and real picks past a truss-mate."""

import numpy as np
import pytest

from uncle_exec.cli import main
from uncle_exec.harvest.hit_curves import PAD_THICKNESS, finger_overlap, hit_trial, summarise


class _Sphere:
    """Stands for a world's ``gt_surface_points``: a sphere of radius ``r`` at ``c`` (its nearest points included)."""

    def __init__(self, c, r):
        self.c, self.r = np.asarray(c, float), float(r)

    def gt_surface_points(self, fid, n, rng):
        u = rng.normal(size=(n, 3))
        u /= np.linalg.norm(u, axis=1, keepdims=True)
        u = np.vstack([u, [[-1.0, 0, 0], [1.0, 0, 0], [0, -1.0, 0], [0, 1.0, 0]]])
        return self.c + self.r * u


def test_finger_overlap_by_hand():
    T = np.eye(4)  # TCP frame = world: x jaw axis, z approach
    w = 0.04
    # a 36 mm neighbour centred 40 mm along +x: nearest surface at 22 mm, finger outer face at 20 + 8 = 28 mm
    ov, side = finger_overlap(_Sphere([0.040, 0, 0], 0.018), 0, 1, T, w)
    assert side == 1 and ov == pytest.approx(0.028 - 0.022, abs=2e-4)
    ov, side = finger_overlap(_Sphere([-0.052, 0, 0], 0.018), 0, 1, T, w)  # on the other side, clear by 6 mm
    assert side == -1 and ov == pytest.approx(w / 2 + PAD_THICKNESS - 0.034, abs=2e-4)
    ov, _ = finger_overlap(_Sphere([0.040, 0, 0.060], 0.018), 0, 1, T, w)  # wholly beyond the finger tips
    assert ov == float("-inf")


def test_summary_rates_and_medians():
    rows = [{"hit_before_close": h, "held": True, "mis_capture": [], "slip": False, "detached": True, "in_basket": b,
             "secure": b, "paper_success": b and not h, "overlap_mm": o, "surface_gap_mm": 5.0,
             "target_displacement_mm": d, "grasp_offset_mm": [x, 0, 0], "neighbour_push_mm": 1.0,
             "peak_force_before_close_n": 0.5 if h else 0.0}
            for h, b, o, d, x in [(True, True, 4.0, 2.0, -3.0), (True, False, 5.0, 4.0, 1.0), (False, True, 3.0, 0.0, 0.0)]]
    s = summarise(rows)
    assert s["n"] == 3 and s["hit_before_close"]["k"] == 2 and s["in_basket"]["k"] == 2 and s["paper_success"]["k"] == 1
    assert s["target_displacement_mm_median"] == 2.0 and s["offset_x_mm_median"] == 1.0 and s["overlap_mm_median"] == 4.0


def test_bad_input_is_one_error_line(capsys):
    assert main(["bench", "hit-curves", "--trials", "0"]) != 0
    assert main(["bench", "hit-curves", "--overlaps", "99"]) != 0
    err = capsys.readouterr().err
    assert "--trials" in err and "--overlaps" in err and "Traceback" not in err


@pytest.mark.slow
def test_a_finger_that_overlaps_the_neighbour_touches_it_before_the_jaws_close():
    clear = hit_trial("clustered", 4000, -0.005)
    assert clear["planned"] and clear["overlap_mm"] == pytest.approx(-5.0, abs=0.5)
    assert not clear["hit_before_close"] and clear["held"]
    push = hit_trial("clustered", 4000, 0.004)
    assert push["overlap_mm"] == pytest.approx(4.0, abs=0.5) and push["surface_gap_mm"] < clear["surface_gap_mm"]
    assert push["hit_before_close"] and set(push["hit_phases"]) & {"transit", "approach", "grip"}
    assert push["peak_force_before_close_n"] > 0.0 and not push["paper_success"]  # a hit fails the criterion


def test_a_neighbour_hung_in_front_sits_where_asked_and_the_patch_is_undone():
    from uncle_exec.harvest.hit_curves import _neighbour_at, _scenario
    from uncle_exec.world import World, scene

    original = scene.place_fruit
    with _neighbour_at(0.030, 0.035):
        w = World.build(_scenario("clustered", 0.01, "w40"), seed=4000)
    try:
        c0, c1 = w.fruits[0].T_world_fruit[:3, 3], w.fruits[1].T_world_fruit[:3, 3]  # calyces as built
        assert c0[0] - c1[0] == pytest.approx(0.030, abs=1e-9)  # nearer the robot (−x)
        assert abs(c1[1] - c0[1]) == pytest.approx(0.035, abs=1e-9)
        assert w.plant is not None and len(w.fruits) == 2
    finally:
        w.close()
    assert scene.place_fruit is original
