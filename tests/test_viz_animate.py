"""Animations: frame counts, and every output format writes a file that reads back."""

import functools

import numpy as np
import pytest

from ppocma.records import PHASE_MEAN, PHASE_VARIANCE
from ppocma_viz import animate, draw, figures as F

# Animations built only to inspect their frames are never rendered, which matplotlib warns about.
pytestmark = pytest.mark.filterwarnings("ignore:Animation was deleted without rendering")


@pytest.fixture(autouse=True)
def _collect_animations():
    yield
    import gc
    import warnings

    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", "Animation was deleted without rendering")
        gc.collect()


@functools.lru_cache(maxsize=None)
def traces():
    return F.didactic_traces(("pg", "ppo", "ppo-cma-m"), seed=0, iterations=3, minibatch_steps=6)


def _frames(anim):
    return list(anim.new_frame_seq())


def test_divergence_animation_plays_each_recorded_step():
    tr = traces()
    joint = {m: tr[m] for m in ("pg", "ppo")}
    anim = F.divergence_animation(joint)
    assert len(_frames(anim)) == 6 + 1 == len(anim.frame_specs)
    assert F.divergence_animation(joint, step_stride=4).frame_specs == [0, 4, 6]
    anim = F.divergence_animation(tr)  # PPO-CMA records 2K steps: 2K + 1 frames
    assert anim.frame_specs == list(range(13))
    fig = anim._fig
    for f in (0, 4, 9, 12):
        anim._func(f)
        for ax, m in zip(fig.axes, tr):
            e = tr[m][0]
            s = anim.frame_states[m][anim.frame_specs.index(f)]
            assert s == F.scaled_step(f, 12, F.n_steps(e))
            (ellipse,) = draw.find(ax, "ellipse")
            assert np.allclose(ellipse.get_xydata(), draw.ellipse_points(e["step_mean"][s, 0], e["step_cov"][s, 0]))


def test_ppo_cma_plays_its_variance_phase_then_its_mean_phase():
    """The order is the point of rank-mu: every variance frame comes before every mean frame,
    the mean does not move in the variance frames, and the mirrored samples appear only in the
    mean frames."""
    cma = F.didactic_traces(("ppo-cma-m",), seed=0, iterations=3, minibatch_steps=30)["ppo-cma-m"]
    anim = F.divergence_animation({"ppo-cma-m": cma}, iteration=3, step_stride=5)
    phases = anim.frame_phases["ppo-cma-m"]
    assert phases[0] is None
    assert phases[1:] == [PHASE_VARIANCE] * 6 + [PHASE_MEAN] * 6
    ax = anim._fig.axes[0]
    e = cma[2]
    for f, phase in zip(anim.frame_specs, phases):
        anim._func(f)
        (mirrored,) = draw.find(ax, "mirrored")
        (history,) = draw.find(ax, "history")
        assert (len(mirrored.get_offsets()) > 0) == (phase == PHASE_MEAN)
        assert (len(history.get_offsets()) > 0) == (phase == PHASE_VARIANCE)  # iteration 3 has a history
        (dot,) = draw.find(ax, "mean")
        if phase == PHASE_VARIANCE:
            assert np.allclose(dot.get_offsets()[0], e["step_mean"][0, 0], atol=1e-6)
        assert ax.title.get_text().split("\n")[1].startswith(
            {None: "before", PHASE_VARIANCE: "variance step", PHASE_MEAN: "mean step"}[phase])


def test_the_teaser_animation_view_is_fixed_and_frames_every_frame():
    """One view for all frames (a view that followed the samples made PPO's shrinking cloud look the
    same size in every frame), holding every frame's samples."""
    tr = {m: traces()[m] for m in ("ppo", "ppo-cma-m")}
    anim = F.teaser_animation(tr)
    assert len(set(anim.frame_limits)) == 1
    for (it, _), limits in zip(anim.frame_specs, anim.frame_limits):
        anim._func((it, 0))
        for ax, t in zip(anim._fig.axes, tr.values()):
            assert (*ax.get_xlim(), *ax.get_ylim()) == limits
            assert draw.inside(t[it - 1]["actions"], limits).all()


def test_teaser_animation_has_a_frame_per_iteration_or_per_step():
    tr = {m: traces()[m] for m in ("ppo", "ppo-cma-m")}
    anim = F.teaser_animation(tr)
    assert len(_frames(anim)) == 3
    per_step = F.teaser_animation(tr, per_step=True)
    assert len(_frames(per_step)) == 3 * (6 + 1)
    strided = F.teaser_animation(tr, per_step=True, step_stride=4)
    assert strided.frame_specs[:3] == [(1, 0), (1, 4), (1, 6)]
    # frame (2, 3) shows PPO's step 3 and PPO-CMA's recorded step 6 (the last variance step)
    per_step._func((2, 3))
    ax_ppo, ax_cma = per_step._fig.axes[:2]
    for ax, e, s in ((ax_ppo, tr["ppo"][1], 3), (ax_cma, tr["ppo-cma-m"][1], 6)):
        (ellipse,) = draw.find(ax, "ellipse")
        assert np.allclose(ellipse.get_xydata(), draw.ellipse_points(e["step_mean"][s, 0], e["step_cov"][s, 0]))
        (pos,) = draw.find(ax, "positive")
        assert np.array_equal(pos.get_offsets(), e["actions"][e["advantages_raw"] > 0])
    # mirrored samples show in PPO-CMA's mean phase only: not at its last variance step, but at its last mean step
    assert len(draw.find(ax_cma, "mirrored")[0].get_offsets()) == 0
    per_step._func((2, 6))
    assert len(draw.find(ax_cma, "mirrored")[0].get_offsets()) == len(tr["ppo-cma-m"][1]["mirrored_actions"]) > 0
    with pytest.raises(ValueError, match="step_stride"):
        F.teaser_animation(tr, per_step=True, step_stride=0)


def test_rank_mu_animation_ends_on_the_recorded_estimates():
    d = F.rank_mu_data(seed=0)
    anim = F.rank_mu_animation(d, tween=3)
    frames = _frames(anim)
    assert len(frames) == 2 + 6
    anim._func(frames[-1])
    emna, rankmu = anim._fig.axes[:2]
    assert np.allclose(draw.find(emna, "ellipse")[0].get_xydata(), draw.ellipse_points(d["new_mean"], d["emna_cov"]))
    assert np.allclose(draw.find(rankmu, "ellipse")[0].get_xydata(), draw.ellipse_points(d["new_mean"], d["rankmu_cov"]))
    anim._func(frames[2 + 2])  # rank-mu: covariance done, mean not yet moved
    (dot,) = draw.find(rankmu, "mean")
    assert np.allclose(dot.get_offsets()[0], d["old_mean"])


@functools.lru_cache(maxsize=None)
def small_animation():
    return F.rank_mu_animation(F.rank_mu_data(seed=0), tween=2)


def test_gif_reads_back_with_pillow(tmp_path):
    from PIL import Image

    path = animate.save_animation(small_animation(), tmp_path / "a.gif")
    with Image.open(path) as im:
        assert im.format == "GIF"
        assert im.n_frames == 6
        assert im.size[0] > 200


def test_mp4_decodes_with_imageio_ffmpeg(tmp_path):
    import imageio_ffmpeg

    path = animate.save_animation(small_animation(), tmp_path / "a.mp4", fps=4)
    assert path.stat().st_size > 1000
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    first = next(reader)
    w, h = meta["size"]
    assert len(first) == w * h * 3
    frame = np.frombuffer(first, dtype=np.uint8).reshape(h, w, 3)
    assert frame.std() > 5  # not a blank frame
    reader.close()


def test_html_is_a_self_contained_deterministic_player(tmp_path):
    (tmp_path / "1").mkdir()
    (tmp_path / "2").mkdir()
    a = animate.save_animation(small_animation(), tmp_path / "1" / "a.html")
    b = animate.save_animation(small_animation(), tmp_path / "2" / "a.html")
    text = a.read_text()
    assert text == b.read_text()
    assert text.count("data:image/png;base64,") == 6
    assert "<script" in text and "http" not in text  # nothing is fetched from the network
    assert "\u25b6" in text  # the play button


def test_bad_suffix_is_refused_and_nothing_is_written(tmp_path):
    keep = tmp_path / "keep.gif"
    keep.write_bytes(b"old")
    with pytest.raises(ValueError, match=r"\.gif, \.mp4, \.html"):
        animate.save_animation(small_animation(), tmp_path / "a.avi")
    with pytest.raises(ValueError, match="needs a matplotlib Animation"):
        animate.save_animation("not an animation", tmp_path / "a.gif")
    assert [p.name for p in tmp_path.iterdir()] == ["keep.gif"]
