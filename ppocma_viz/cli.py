"""Command line ``ppocma-viz``: the paper's figures and animations as files, and the viewer.

    ppocma-viz figure teaser --out teaser.png          # also .svg, .pdf
    ppocma-viz figure divergence --out fig2.pdf --steps 0,10,25,50,100
    ppocma-viz figure rank-mu --out fig3.svg
    ppocma-viz figure variance --out variance.png --iterations 20
    ppocma-viz animate teaser --out teaser.gif         # also .mp4, .html
    ppocma-viz animate teaser --per-step --step-stride 10 --out teaser_steps.mp4
    ppocma-viz animate divergence --out fig2.html
    ppocma-viz panel-data --out book/static/panel      # the kernel-free slider panel's data
    ppocma-viz viewer ...                              # see ppocma-viz viewer --help
    ppocma-viz plot runs/h0 runs/h1 --out curves.png   # learning curves of `ppocma train` runs
    ppocma-viz figure sensitivity --results runs/fig4/results.csv --out fig4.png   # from `ppocma sweep`
    ppocma-viz figure ablation --results runs/table1/results.csv --out table1.png
    ppocma-viz figure task-curves --results runs/suite/results.csv --out curves.png

The same seed writes the same file each time (PyTorch runs on one thread here for that reason).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Sequence

from ppocma.utils import argtypes as T
from ppocma.runs import CSV_COLUMNS
from ppocma.utils.fileio import check_writable, describe_os_error, reader_gone

_N = T.bounded_int(1, T.MAX_DIDACTIC_N, "every sample of every iteration is recorded")
_K = T.bounded_int(1, T.MAX_DIDACTIC_K, "the records keep the policy after every minibatch step")
_ITERATIONS = T.bounded_int(1, T.MAX_ITERATIONS, "each iteration's records stay in memory")

FIGURE_NAMES = ("teaser", "divergence", "rank-mu", "variance")
SWEEP_FIGURES = ("sensitivity", "ablation", "task-curves")
"""Figures drawn from a ``ppocma sweep`` results table (``--results``) rather than from fresh runs."""
ANIMATION_NAMES = ("teaser", "divergence", "rank-mu")


def _ints(text: str) -> list[int]:
    try:
        values = [int(x) for x in text.split(",") if x.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated integers like 1,5,9,20, got {text!r}") from None
    if not values:
        raise argparse.ArgumentTypeError("expected at least one integer")
    if not all(0 <= v <= 2 * T.MAX_DIDACTIC_K * T.MAX_ITERATIONS for v in values):
        raise argparse.ArgumentTypeError(f"expected integers >= 0 (iterations or minibatch steps), got {text!r}")
    return values


def _int_list(name: str):
    """Comma-separated integers within the panel grid's limit for ``name`` (:data:`panel_data.LIMITS`)."""
    from .panel_data import LIMITS

    low, high, why = LIMITS[name]
    one = T.bounded_int(low, high, why)

    def parse(text: str) -> list[int]:
        values = [one(x.strip()) for x in text.split(",") if x.strip()]
        if not values:
            raise argparse.ArgumentTypeError(f"expected comma-separated integers {low}..{high}, got {text!r}")
        return values

    return parse


def _clip_ranges(text: str) -> list[float]:
    one = T.bounded_float(0.0, 1.0, "a clip range", open_low=True)
    values = [one(x.strip()) for x in text.split(",") if x.strip()]
    if not values:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers like 0.05,0.2, got {text!r}")
    return values


def _names(text: str) -> list[str]:
    names = [x.strip() for x in text.split(",") if x.strip()]
    if not names:
        raise argparse.ArgumentTypeError(f"expected comma-separated method names like ppo,ppo-cma-m, got {text!r}")
    return names


def _run_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--out", required=True, help="output file")
    p.add_argument("--seed", type=T.seed, default=0, help=f"seed of the runs, 0..{T.MAX_SEED} (default 0)")
    p.add_argument("--methods", type=_names, default=None,
                   help="comma-separated methods (pg, pg-pos, ppo, ppo-cma, ppo-cma-m); default: the paper's")
    p.add_argument("--iterations", type=_ITERATIONS, default=None,
                   help="iterations to run (teaser/variance default 20; divergence 1)")
    p.add_argument("--N", type=_N, default=None,
                   help=f"N: actions per iteration (default 64, at most {T.MAX_DIDACTIC_N})")
    p.add_argument("--K", type=_K, default=None, help="K: minibatch steps per phase (default 100)")
    p.add_argument("--H", type=T.bounded_int(1, T.MAX_H, "the history buffer keeps H iterations of samples"),
                   default=None, help="H: history length of PPO-CMA (default 5)")
    p.add_argument("--eps", type=T.finite_float, default=None, help="epsilon: PPO's clip range (default 0.2)")
    p.add_argument("--lr", type=T.positive_float, default=None, help="Adam learning rate (default 5e-4)")
    p.add_argument("--dpi", type=T.dpi, default=None, help=f"resolution, {T.MIN_DPI}..{T.MAX_DPI} (default 100)")


def build_parser(argv: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The argument parser; the viewer's arguments are added only when ``argv`` asks for it."""
    parser = T.Parser(prog="ppocma-viz", description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.RawDescriptionHelpFormatter,
                                     epilog="\n\n".join(__doc__.split("\n\n")[1:]))
    sub = parser.add_subparsers(dest="command", required=True)

    f = sub.add_parser("figure", help="write one of the paper's figures (.png, .svg, .pdf)")
    f.add_argument("name", choices=FIGURE_NAMES + SWEEP_FIGURES)
    _run_args(f)
    f.add_argument("--results", default=None,
                   help="sensitivity, ablation, task-curves: the results.csv of `ppocma sweep` (or its folder)")
    f.add_argument("--panels", type=_ints, default=None, help="teaser: iterations shown (default 1,5,9,20)")
    f.add_argument("--steps", type=_ints, default=None, help="divergence: minibatch steps shown (default 0,K/10,K/4,K/2,K)")
    f.set_defaults(func=cmd_figure)

    a = sub.add_parser("animate", help="write an animation (.gif, .mp4, .html)")
    a.add_argument("name", choices=ANIMATION_NAMES)
    _run_args(a)
    a.add_argument("--per-step", action="store_true", help="teaser: a frame per minibatch step")
    a.add_argument("--step-stride", type=_K, default=1, help="teaser --per-step and divergence: every n-th minibatch step (default 1)")
    a.add_argument("--fps", type=T.fps, default=None,
                   help=f"frames per second, {T.MIN_FPS:g}..{T.MAX_FPS:g} (default: the animation's own)")
    a.set_defaults(func=cmd_animate)

    pd = sub.add_parser("panel-data", help="precompute the kernel-free slider panel's runs into data-*.js files")
    pd.add_argument("--out", required=True, help="folder of the panel (book/static/panel), created if missing")
    from .panel_data import LIMITS, MAX_PROCESSES

    pd.add_argument("--processes", type=T.bounded_int(1, MAX_PROCESSES, "each is a Python with torch of its own"),
                    default=2, help=f"runs in parallel, one torch thread each, at most {MAX_PROCESSES} (default 2)")
    pd.add_argument("--N", type=_int_list("N"), default=None,
                    help=f"N values, each at most {LIMITS['N'][1]} (default 16,32,64,128,256)")
    pd.add_argument("--H", type=_int_list("H"), default=None,
                    help=f"H values of PPO-CMA, each at most {LIMITS['H'][1]} (default 1,3,5,9)")
    pd.add_argument("--eps", type=_clip_ranges, default=None,
                    help="epsilon values of PPO, each > 0 and <= 1 (default 0.05,0.1,0.2,0.3)")
    pd.add_argument("--seeds", type=_int_list("seed"), default=None, help=f"seeds, 0..{T.MAX_SEED} (default 0,1,2)")
    pd.add_argument("--methods", type=_names, default=None, help="methods (default pg,pg-pos,ppo,ppo-cma,ppo-cma-m)")
    pd.add_argument("--iterations", type=_ITERATIONS, default=None,
                    help=f"iterations per run, at most {T.MAX_ITERATIONS} (default 20)")
    pd.add_argument("--K", type=_K, default=None,
                    help=f"K: minibatch steps per phase, at most {T.MAX_DIDACTIC_K} (default 100)")
    pd.add_argument("--step-stride", type=T.bounded_int(*LIMITS["step_stride"]), default=None,
                    help="keep every n-th minibatch step (default 5)")
    pd.add_argument("--cache", default=None,
                    help="folder that keeps each finished run, so an interrupted build resumes (default: none)")
    pd.add_argument("--reuse", action="store_true",
                    help="keep the runs already in --out's data files (same iterations, stride and quantisation) "
                         "and run only the missing ones, e.g. new seeds")
    pd.set_defaults(func=cmd_panel_data)

    p = sub.add_parser("plot", help="learning curves of `ppocma train` runs (mean and std over seeds, Fig. 5 style)")
    p.add_argument("run_dirs", nargs="+")
    p.add_argument("--out", required=True, help="figure file: .png, .pdf or .svg")
    p.add_argument("--y", default="mean_return", choices=[c for c in CSV_COLUMNS if c != "iteration"],
                   help="the column to plot (default mean_return)")
    p.add_argument("--title", default=None)
    p.add_argument("--dpi", type=T.dpi, default=150, help=f"resolution, {T.MIN_DPI}..{T.MAX_DPI} (default 150)")
    p.set_defaults(func=cmd_plot)

    v = sub.add_parser("viewer", help="the browser viewer (see ppocma-viz viewer --help)", add_help=False)
    args = list(sys.argv[1:] if argv is None else argv)
    if args[:1] == ["viewer"]:
        try:
            from . import viewer
        except ImportError as exc:
            v.add_argument("-h", "--help", action="help")
            v.set_defaults(func=lambda _a: _fail(f"the viewer is not available: {exc}"))
        else:
            v.add_argument("-h", "--help", action="help", help="show this help message and exit")
            viewer.add_arguments(v)
            v.set_defaults(func=viewer.run)
    return parser


def _fail(message: str) -> int:
    return T.fail("ppocma-viz", message)


def _overrides(args) -> dict:
    names = {"N": "iteration_budget", "K": "minibatch_steps", "H": "history_len", "eps": "clip_eps",
             "lr": "learning_rate"}
    return {field: getattr(args, a) for a, field in names.items() if getattr(args, a) is not None}


def _check_out(path: str, allowed: Sequence[str]) -> Path | None:
    out = Path(path)
    if out.suffix.lower() not in allowed:
        _fail(f"--out {path!r}: the file name must end in {', '.join(allowed)}")
        return None
    if not out.parent.exists():
        _fail(f"--out {path!r}: the folder {str(out.parent)!r} does not exist")
        return None
    check_writable(out)  # before the runs and the drawing, not after
    return out


def _traces(args, default_methods, default_iterations):
    from .figures import didactic_traces

    methods = args.methods or list(default_methods)
    iterations = args.iterations or default_iterations
    return didactic_traces(methods, seed=args.seed, iterations=iterations, **_overrides(args))


def _setup() -> None:
    import matplotlib

    matplotlib.use("Agg")
    import torch

    torch.set_num_threads(1)


def cmd_plot(args) -> int:
    from ppocma.runs import read_run

    from . import figures as F

    out = _check_out(args.out, F.SAVE_SUFFIXES)
    if out is None:
        return 2
    for d in args.run_dirs:
        read_run(d)  # a clear error for a bad directory before anything is drawn
    _setup()
    from .curves import learning_curves

    F.save_figure(learning_curves(args.run_dirs, y=args.y, title=args.title), out, dpi=args.dpi)
    print(f"wrote {out}")
    return 0


def cmd_figure(args) -> int:
    from . import figures as F

    out = _check_out(args.out, F.SAVE_SUFFIXES)
    if out is None:
        return 2
    if args.name in SWEEP_FIGURES and args.results is None:
        return _fail(f"figure {args.name} draws a `ppocma sweep` results table: pass --results DIR/results.csv")
    _setup()
    if args.name in SWEEP_FIGURES:
        from . import sensitivity as V

        draw = {"sensitivity": V.sensitivity_figure, "ablation": V.ablation_figure,
                "task-curves": V.task_curves_figure}[args.name]
        fig = draw(args.results)
    elif args.name == "teaser":
        panels = args.panels or list(F.TEASER_ITERATIONS)
        traces = _traces(args, F.TEASER_METHODS, args.iterations or max(panels))
        # the panel of distance / std over seeds, from the shipped `methods` study when it is there and
        # holds these methods at these settings (the authors' didactic settings, 20 iterations)
        study = F.shipped_study() if not _overrides(args) and (args.iterations or max(panels)) == 20 else None
        if study is not None and not all(m in study.variants for m in traces):
            study = None
        fig = F.teaser_figure(traces, iterations=panels, seed=args.seed, study=study)
    elif args.name == "divergence":
        traces = _traces(args, F.DIVERGENCE_METHODS, 1)
        fig = F.divergence_figure(traces, steps=args.steps)
    elif args.name == "variance":
        from ppocma.config import METHODS

        fig = F.variance_figure(_traces(args, METHODS, 20))
    else:
        fig = F.rank_mu_figure(seed=args.seed)
    F.save_figure(fig, out, dpi=args.dpi)
    print(f"wrote {out}")
    return 0


def cmd_animate(args) -> int:
    from . import animate
    from . import figures as F

    out = _check_out(args.out, animate.ANIMATION_SUFFIXES)
    if out is None:
        return 2
    _setup()
    if args.name == "teaser":
        traces = _traces(args, F.TEASER_METHODS, 20)
        anim = F.teaser_animation(traces, per_step=args.per_step, step_stride=args.step_stride)
    elif args.name == "divergence":
        anim = F.divergence_animation(_traces(args, F.DIVERGENCE_METHODS, 1), step_stride=args.step_stride)
    else:
        anim = F.rank_mu_animation(seed=args.seed)
    animate.save_animation(anim, out, fps=args.fps, dpi=args.dpi)
    print(f"wrote {out} ({len(anim.frame_specs)} frames)")
    return 0


def cmd_panel_data(args) -> int:
    from .panel_data import PanelGrid, build_panel_data

    fields = {}
    for arg, name in (("N", "N"), ("H", "H"), ("eps", "epsilon"), ("seeds", "seed"), ("methods", "methods")):
        if getattr(args, arg) is not None:
            fields[name] = tuple(getattr(args, arg))
    if args.iterations is not None:
        fields["iterations"] = args.iterations
    if args.step_stride is not None:
        fields["step_stride"] = args.step_stride
    if args.K is not None:
        fields["overrides"] = {"minibatch_steps": args.K}
    grid = PanelGrid(**fields)
    _setup()
    index = build_panel_data(args.out, grid, processes=args.processes, cache=args.cache, reuse=args.reuse)
    runs = len(grid.runs())
    kept = f", {index['reused']} of them kept from the old files" if args.reuse else ""
    print(f"wrote {len(index['methods']) + 1} data files for {runs} runs{kept} to {args.out} ({index['bytes']} bytes)")
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    args_list = list(sys.argv[1:] if argv is None else argv)
    parser = build_parser(args_list)
    args = parser.parse_args(args_list)
    try:
        status = int(args.func(args) or 0)
        sys.stdout.flush()  # here, so that a reader gone by now is met below, not at exit
        return status
    except BrokenPipeError:  # the reader went away (`ppocma-viz ... | head`)
        return reader_gone()
    except ValueError as exc:
        return _fail(str(exc))
    except OSError as exc:
        return _fail(describe_os_error(exc))


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
