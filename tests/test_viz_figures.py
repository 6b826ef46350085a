"""The paper's figures are checked against the records they were drawn from."""

import functools

import numpy as np
import pytest
from matplotlib.colors import to_hex

from ppocma.es import CMAES
from ppocma.records import PHASE_JOINT, PHASE_MEAN, PHASE_VARIANCE
from ppocma_viz import draw, figures as F, style

SMALL = dict(iterations=3, minibatch_steps=10)  # K = 10 keeps the runs short; the claims do not need K = 100


@functools.lru_cache(maxsize=None)
def traces(methods=("pg", "ppo", "ppo-cma-m"), seed=0):
    return F.didactic_traces(methods, seed=seed, **SMALL)


@functools.lru_cache(maxsize=None)
def k30():
    """PPO and PPO-CMA with K = 30: enough critic steps that some samples have positive advantages."""
    return F.didactic_traces(("ppo", "ppo-cma-m"), seed=0, iterations=3, minibatch_steps=30)


def with_history():
    """PPO-CMA whose iteration 3 has a history with positive samples."""
    return k30()["ppo-cma-m"]


@functools.lru_cache(maxsize=None)
def es_trace():
    es = CMAES([1.0, 1.0], 0.5, seed=0, record=True)
    X = es.ask()
    es.tell(X, np.sum(X**2, axis=1))
    return es.trace


def _check_samples(ax, entry):
    """The panel's green and red points are the recorded actions with A > 0 and A <= 0."""
    adv = entry["advantages_raw"]
    (pos,), (neg,) = draw.find(ax, "positive"), draw.find(ax, "negative")
    assert np.array_equal(pos.get_offsets(), entry["actions"][adv > 0])
    assert np.array_equal(neg.get_offsets(), entry["actions"][adv <= 0])
    assert to_hex(pos.get_facecolor()[0]) == style.POSITIVE
    assert to_hex(neg.get_facecolor()[0]) == style.NEGATIVE


def _in_view(ax, points) -> np.ndarray:
    return draw.inside(points, (*ax.get_xlim(), *ax.get_ylim()))


def _check_view(ax, samples, mean):
    """The panel frames its samples and mean, and is not the old fixed box much larger than them."""
    assert _in_view(ax, samples).all() and _in_view(ax, mean).all()
    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
    assert np.isclose(x1 - x0, y1 - y0)  # square: circles stay round
    pts = np.concatenate([samples, [[0.0, 0.0]]])
    assert x1 - x0 < 1.5 * np.ptp(pts, axis=0).max()
    assert draw.find(ax, "note")[0].get_text() == ""  # nothing to report


def _check_teaser_view(axes, entries):
    """The teaser's panels share one view (sizes compare across iterations and methods), which
    frames every panel's samples and mean and is not the old fixed box much larger than all of them."""
    views = {(*ax.get_xlim(), *ax.get_ylim()) for ax in axes}
    assert len(views) == 1, views
    for ax, e in zip(axes, entries):
        assert _in_view(ax, e["actions"]).all() and _in_view(ax, e["step_mean"][0, 0]).all()
    (x0, x1, y0, y1), = views
    assert np.isclose(x1 - x0, y1 - y0)  # square: circles stay round
    pts = np.concatenate([e["actions"] for e in entries] + [[[0.0, 0.0]]])
    assert x1 - x0 < 1.5 * np.ptp(pts, axis=0).max()


def _check_ellipse(line, mean, cov):
    assert np.allclose(line.get_xydata(), draw.ellipse_points(mean, cov))


# --- teaser ----------------------------------------------------------------------------------------

def test_teaser_panels_match_their_records():
    tr = traces()
    fig = F.teaser_figure({m: tr[m] for m in ("ppo", "ppo-cma-m")}, iterations=(1, 3))
    axes = np.array(fig.axes).reshape(2, 2)
    for r, m in enumerate(("ppo", "ppo-cma-m")):
        for c, it in enumerate((1, 3)):
            ax, e = axes[r, c], tr[m][it - 1]
            _check_samples(ax, e)
            (ellipse,) = draw.find(ax, "ellipse")  # one policy, the one the samples came from
            _check_ellipse(ellipse, e["step_mean"][0, 0], e["step_cov"][0, 0])
            (dot,) = draw.find(ax, "mean")
            assert np.allclose(dot.get_offsets()[0], e["step_mean"][0, 0])
            assert len(draw.find(ax, "contour")) == 5
            if it > 1:
                (trail,) = draw.find(ax, "trail")
                assert np.allclose(trail.get_xydata(), [tr[m][j]["step_mean"][0, 0] for j in range(it)])
    _check_teaser_view(axes.ravel(), [tr[m][it - 1] for m in ("ppo", "ppo-cma-m") for it in (1, 3)])
    # PPO has no mirrored samples; PPO-CMA's are 2 mu - a of exactly the negative-advantage samples
    assert draw.find(axes[0, 0], "mirrored") == []
    e = tr["ppo-cma-m"][0]
    neg = np.flatnonzero(e["advantages_raw"] < 0)
    assert np.array_equal(e["mirrored_index"], neg) and neg.size > 0
    (mirrored,) = draw.find(axes[1, 0], "mirrored")
    mu = e["step_mean"][0, 0]
    assert np.allclose(mirrored.get_offsets(), 2 * mu - e["actions"][neg])
    assert to_hex(mirrored.get_edgecolor()[0]) == style.MIRRORED


def _labels(fig):
    (legend,) = fig.legends
    return [t.get_text() for t in legend.get_texts()]


def test_legends_list_only_what_the_panels_draw():
    tr = traces()
    labels = _labels(F.teaser_figure({m: tr[m] for m in ("ppo", "ppo-cma-m")}, iterations=(1, 3)))
    any_positive = any((tr[m][i]["advantages_raw"] > 0).any() for m in ("ppo", "ppo-cma-m") for i in (0, 2))
    assert ("sample, A > 0" in labels) == any_positive  # with K = 10 the critic may give none at all
    labels = _labels(F.teaser_figure(k30(), iterations=(1, 3)))
    assert labels == ["sample, A > 0", "sample, A \u2264 0", "mirrored 2\u03bc \u2212 a", "policy mean, 1 std",
                      "path of the mean", "optimum"]
    pg_only = F.didactic_traces(("pg", "pg-pos"), seed=0, **SMALL)
    labels = _labels(F.teaser_figure(pg_only, iterations=(1, 2)))
    assert not any("mirrored" in t for t in labels) and "path of the mean" in labels
    assert "path of the mean" not in _labels(F.teaser_figure(pg_only, iterations=(1,)))  # one iteration: no trail
    labels = _labels(F.divergence_figure(pg_only, steps=[0, 5]))
    assert not any("mirrored" in t for t in labels) and "policy before the phase" in labels
    assert "history: earlier A > 0" not in labels
    labels = _labels(F.divergence_figure({"ppo-cma-m": with_history()}, steps=[0, 5], iteration=3))
    assert "mirrored 2\u03bc \u2212 a" in labels and "history: earlier A > 0" in labels


def test_pg_leaves_the_view_and_its_panel_says_so():
    """PG walks to the action limit in its first iteration; the view (one for all panels) stays on
    PG-pos's samples and PG's panels from iteration 2 on name what is off view."""
    runs = F.didactic_traces(("pg", "pg-pos"), seed=0, iterations=2)  # K = 100: PG needs the steps to walk off
    fig = F.teaser_figure(runs, iterations=(1, 2))
    axes = np.array(fig.axes).reshape(2, 2)
    _check_teaser_view(axes[1], [runs["pg-pos"][it - 1] for it in (1, 2)])
    assert {(*ax.get_xlim(), *ax.get_ylim()) for ax in axes[0]} == {(*axes[1, 0].get_xlim(), *axes[1, 0].get_ylim())}
    for c, it in enumerate((1, 2)):
        pg = runs["pg"][it - 1]
        note = draw.find(axes[0, c], "note")[0].get_text()
        if it == 1:
            assert note == "" and _in_view(axes[0, c], pg["actions"]).all()
        else:
            assert not _in_view(axes[0, c], pg["actions"]).any()
            assert "all samples off view" in note and "mean off view" in note
            m = pg["step_mean"][0, 0]
            assert f"({m[0]:.2f}, {m[1]:.2f})" in note
    # within iteration 1, PG's last ellipse is off view and its last panel says so; PG-pos's is not
    fig = F.divergence_figure(runs, steps=[0, 100])
    a = np.array(fig.axes).reshape(2, 2)
    assert "mean off view" in draw.find(a[0, 1], "note")[0].get_text()
    assert draw.find(a[1, 1], "note")[0].get_text() == ""
    assert _in_view(a[0, 1], runs["pg"][0]["actions"]).all()


def test_the_reference_ellipse_is_drawn_above_the_samples_and_the_policy():
    fig = F.divergence_figure({"ppo": traces()["ppo"]}, steps=[0, 5])
    ax = fig.axes[1]
    (ref,) = draw.find(ax, "reference")
    (ellipse,) = draw.find(ax, "ellipse")
    samples = draw.find(ax, "positive") + draw.find(ax, "negative")
    assert ref.get_zorder() > ellipse.get_zorder() > max(s.get_zorder() for s in samples)
    assert ref.get_linewidth() >= 1.2 and ref.get_color() != style.MEAN and ref.get_linestyle() != "-"


@pytest.mark.filterwarnings("ignore:Animation was deleted without rendering")
def test_legends_fit_inside_their_figures_and_rasters_are_sharp():
    tr = traces()
    figs = [F.teaser_figure({m: tr[m] for m in ("ppo", "ppo-cma-m")}, iterations=(1, 3)),
            F.divergence_figure(tr, steps=[0, 10]),
            F.teaser_animation({m: tr[m] for m in ("ppo", "ppo-cma-m")}, per_step=True)._fig,
            F.divergence_animation(tr)._fig,
            F.divergence_animation({"ppo-cma-m": tr["ppo-cma-m"]})._fig]
    for fig in figs:
        assert fig.dpi >= 150
        fig.canvas.draw()
        box = fig.bbox
        for legend in fig.legends:
            ext = legend.get_window_extent()
            assert ext.x0 >= box.x0 - 1 and ext.x1 <= box.x1 + 1 and ext.y0 >= box.y0 - 1, "legend cut off"


def test_the_history_is_the_earlier_positive_samples_within_h():
    tr = with_history()
    assert F.history_samples(tr, 1).shape == (0, 2)
    h = F.history_samples(tr, 3)
    assert h.shape[0] > 0
    expected = np.concatenate([tr[j]["actions"][tr[j]["advantages"] > 0] for j in (0, 1)])
    assert np.array_equal(h, expected)
    assert F.history_samples(traces()["ppo"], 3).shape == (0, 2)  # no variance network, no history


def test_the_same_seed_gives_every_method_the_same_first_samples():
    tr = traces()
    first = [tr[m][0]["actions"] for m in tr]
    assert all(np.array_equal(first[0], a) for a in first[1:])


def test_teaser_rejects_an_es_record_and_out_of_range_iterations():
    with pytest.raises(ValueError, match="kind 'policy'"):
        F.teaser_figure({"ppo": es_trace()}, iterations=(1,))
    with pytest.raises(ValueError, match="kind 'policy'"):
        F.teaser_animation({"ppo": es_trace()})
    with pytest.raises(ValueError, match=r"allowed 1\.\.3"):
        F.teaser_figure({"ppo": traces()["ppo"]}, iterations=(1, 20))
    with pytest.raises(ValueError, match="needs a dict"):
        F.teaser_figure([1, 2, 3])


def test_a_three_dimensional_record_is_refused_with_the_reason():
    from ppocma.didactic import run_didactic

    tr = run_didactic("ppo", iterations=1, dim=3, minibatch_steps=2)
    with pytest.raises(ValueError, match="2-D action space; the trace has D = 3"):
        F.teaser_figure({"ppo": tr}, iterations=(1,))


# --- divergence ----------------------------------------------------------------------------------

def test_divergence_rows_and_ellipses_match_the_minibatch_steps():
    tr = traces()
    steps = [0, 1, 5, 10]
    fig = F.divergence_figure(tr, steps=steps)
    rows = F.divergence_rows(tr)
    assert [(m, p) for m, _, p in rows] == [("pg", PHASE_JOINT), ("ppo", PHASE_JOINT),
                                           ("ppo-cma-m", PHASE_VARIANCE), ("ppo-cma-m", PHASE_MEAN)]
    axes = np.array(fig.axes).reshape(len(rows), len(steps))
    for r, (m, _, phase) in enumerate(rows):
        e = tr[m][0]
        states = F.phase_states(e, phase)
        assert len(states) == 10 + 1
        ellipses = [line for ax in axes[r] for line in draw.find(ax, "ellipse")]
        assert len(ellipses) == len(steps)  # one per minibatch step drawn
        for ax, k, line in zip(axes[r], steps, ellipses):
            _check_samples(ax, e)
            _check_ellipse(line, e["step_mean"][states[k], 0], e["step_cov"][states[k], 0])
            # mirrored samples appear only where they are used: PPO-CMA's mean phase
            assert bool(draw.find(ax, "mirrored")) == (phase == PHASE_MEAN)
    # the variance phase holds the mean fixed, the mean phase the variance
    var_states = F.phase_states(tr["ppo-cma-m"][0], PHASE_VARIANCE)
    mean_states = F.phase_states(tr["ppo-cma-m"][0], PHASE_MEAN)
    e = tr["ppo-cma-m"][0]
    assert np.allclose(e["step_mean"][var_states], e["step_mean"][var_states[0]], atol=1e-6)
    assert np.allclose(e["step_cov"][mean_states], e["step_cov"][mean_states[0]], atol=1e-9)
    assert mean_states[0] == var_states[-1] == 10


def test_divergence_steps_are_checked():
    with pytest.raises(ValueError, match=r"step 11 is out of range; allowed 0\.\.10"):
        F.divergence_figure(traces(), steps=[0, 11])
    with pytest.raises(ValueError, match="no trace for"):
        F.divergence_figure({"pg": traces()["pg"]}, methods=("pg", "ppo"))
    with pytest.raises(ValueError, match="kind 'policy'"):
        F.divergence_figure({"pg": es_trace()})


def test_scaled_step_maps_frames_onto_two_phases():
    assert [F.scaled_step(k, 10, 10) for k in (0, 3, 10)] == [0, 3, 10]
    assert [F.scaled_step(k, 10, 20) for k in (0, 3, 5, 10)] == [0, 6, 10, 20]


# --- rank-mu --------------------------------------------------------------------------------------

def test_rank_mu_panels_draw_emna_and_rank_mu_from_the_same_samples():
    d = F.rank_mu_data(seed=3)
    fig = F.rank_mu_figure(d)
    a, b, c, dd = fig.axes
    # A: every sample and the distribution they came from
    (samples,) = [x for x in a.get_children() if x.get_gid() == "sample"]
    assert np.array_equal(samples.get_offsets(), d["samples"])
    _check_ellipse(draw.find(a, "ellipse")[0], d["old_mean"], d["old_cov"])
    # B: the worst half pruned, the rest sized by weight
    (pruned,), (weighted,) = draw.find(b, "pruned"), draw.find(b, "weighted")
    sel = d["weights"] > 0
    assert sel.sum() == len(d["weights"]) // 2
    assert np.array_equal(pruned.get_offsets(), d["samples"][~sel])
    assert np.array_equal(weighted.get_offsets(), d["samples"][sel])
    sizes = weighted.get_sizes()
    order = np.argsort(d["weights"][sel])
    assert np.all(np.diff(sizes[order]) >= 0) and sizes.max() > 3 * sizes.min()
    # C is EMNA's covariance, D the rank-mu one, both at the new mean
    _check_ellipse(draw.find(c, "ellipse")[0], d["new_mean"], d["emna_cov"])
    _check_ellipse(draw.find(dd, "ellipse")[0], d["new_mean"], d["rankmu_cov"])
    assert np.allclose(draw.find(c, "mean")[0].get_offsets()[0], d["new_mean"])
    # the paper's point: rank-mu is larger than EMNA's estimate along the step of the mean
    step = d["new_mean"] - d["old_mean"]
    step /= np.linalg.norm(step)
    assert step @ d["rankmu_cov"] @ step > 2 * step @ d["emna_cov"] @ step


def test_rank_mu_accepts_an_es_trace_and_refuses_a_policy_trace():
    fig = F.rank_mu_figure(es_trace())
    e = es_trace()[0]
    assert np.allclose(draw.find(fig.axes[0], "ellipse")[0].get_xydata(),
                       draw.ellipse_points(e["old_mean"], e["old_cov"]))
    with pytest.raises(ValueError, match="kind 'es'"):
        F.rank_mu_figure(traces()["ppo"])
    with pytest.raises(ValueError, match="missing keys"):
        F.rank_mu_figure({"samples": np.zeros((4, 2))})


# --- variance --------------------------------------------------------------------------------------

def test_variance_figure_plots_the_recorded_std_and_distance():
    tr = traces()
    fig = F.variance_figure(tr)
    ax_std, ax_dist = fig.axes
    for m, t in tr.items():
        (std_line,) = [x for x in ax_std.get_lines() if x.get_gid() == m]
        (dist_line,) = [x for x in ax_dist.get_lines() if x.get_gid() == m]
        std = [np.mean(np.sqrt(np.diag(t[0]["step_cov"][0, 0])))] + \
              [np.mean(np.sqrt(np.diag(e["step_cov"][-1, 0]))) for e in t]
        dist = [np.linalg.norm(t[0]["step_mean"][0, 0])] + [np.linalg.norm(e["step_mean"][-1, 0]) for e in t]
        assert np.allclose(std_line.get_ydata(), std)
        assert np.allclose(dist_line.get_ydata(), dist)
        assert list(std_line.get_xdata()) == [0, 1, 2, 3]
    with pytest.raises(ValueError, match="kind 'policy'"):
        F.variance_figure({"ppo": es_trace()})


# --- files -----------------------------------------------------------------------------------------

@pytest.mark.parametrize("suffix", [".png", ".svg", ".pdf"])
def test_the_same_seed_writes_the_same_bytes(tmp_path, suffix):
    a = F.save_figure(F.rank_mu_figure(seed=1), tmp_path / f"a{suffix}")
    b = F.save_figure(F.rank_mu_figure(seed=1), tmp_path / f"b{suffix}")
    c = F.save_figure(F.rank_mu_figure(seed=2), tmp_path / f"c{suffix}")
    assert a.read_bytes() == b.read_bytes()
    assert a.read_bytes() != c.read_bytes()
    assert a.stat().st_size > 1000


@pytest.mark.slow  # several seconds: out of make test-fast's two minutes
def test_two_runs_with_the_same_seed_draw_the_same_png(tmp_path):
    figs = [F.teaser_figure(F.didactic_traces(("ppo", "ppo-cma-m"), seed=5, iterations=2, minibatch_steps=5),
                            iterations=(1, 2)) for _ in range(2)]
    a, b = (F.save_figure(f, tmp_path / f"{i}.png") for i, f in enumerate(figs))
    assert a.read_bytes() == b.read_bytes()
    from PIL import Image

    with Image.open(a) as im:
        assert im.size[0] > 300 and im.size[1] > 300


def test_save_figure_refuses_unknown_suffixes_and_keeps_existing_files(tmp_path):
    fig = F.rank_mu_figure(seed=0)
    target = tmp_path / "keep.png"
    target.write_bytes(b"old")
    with pytest.raises(ValueError, match=r"\.png, \.svg, \.pdf"):
        F.save_figure(fig, tmp_path / "x.jpg")
    with pytest.raises(ValueError, match="does not exist"):
        F.save_figure(fig, tmp_path / "missing" / "x.png")
    assert target.read_bytes() == b"old"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.png"]


def test_lazy_package_exports():
    import ppocma_viz

    assert ppocma_viz.teaser_figure is F.teaser_figure
    assert callable(ppocma_viz.explore)
    with pytest.raises(AttributeError):
        ppocma_viz.no_such_name
