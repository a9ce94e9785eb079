"""``casmbs animate DIR --out motion.mp4|.gif``: a video of any result folder's motion.

The folder is a ``simulate`` folder (``summary.json``) or a ``solve`` folder (``result.json``),
each with its ``trajectory.npz``; a ``report`` folder holds one case per sub-folder and
is refused with the list of its cases. The problem is rebuilt from the file's
``problem`` name and parameters (``problems/<name>.py`` of this repository, or
``problem_path``). Frames are those of :mod:`.viewer_data` (the same magnification about
the rigid reference, the constrained deviations), drawn by matplotlib (Agg) and encoded at
:data:`.viewer_data.FPS` frames per second: ``.mp4`` through imageio-ffmpeg's own ffmpeg
(the ``view`` extra), ``.gif`` through Pillow (matplotlib's PillowWriter). A spatial model
(:class:`~casmbs.fem.model3d.SpatialModel`) is drawn in 3-D (:mod:`.animate3d`: the frames of
:mod:`.viewer_data3d` projected along ``view``, elevation and azimuth in degrees); ``.html``
writes the interactive page of ``simulate``'s motion.html instead (:mod:`.viewer_pages`, Plotly:
the 3-D scene for a spatial model), the result's formulation only.
"""
from __future__ import annotations

import json
import subprocess
from pathlib import Path

import numpy as np

from ..errors import CasmbsError, InputError
from . import viewer, viewer_data as vd
from .animate_panel import measure_panel
from .viewer3d import motion_builder
from .viewer_data3d import Motion3D

FORMATS = (".mp4", ".gif", ".html")
#: how the formats read in an error
FORMATS_TEXT = ".mp4, .gif or .html"
#: the video formats (.html is the interactive page)
VIDEO = (".mp4", ".gif")
#: video resolution: 10 x 5 inch at 80 dpi = 800 x 400 pixels (libx264 needs even sizes)
DPI = 80


def result_file(folder: Path) -> Path:
    """The folder's summary.json or result.json; InputError naming the cases of a report folder."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError(f"animate {str(folder)!r}: not a folder")
    for name in ("result.json", "summary.json"):
        if (folder / name).is_file() and (folder / "trajectory.npz").is_file():
            return folder / name
    cases = sorted(p.parent.name for p in folder.glob("*/trajectory.npz"))
    if cases:
        raise InputError(f"animate {str(folder)!r}: a folder of several cases; give one of them, e.g. "
                         f"{str(folder / cases[0])!r} (cases: {', '.join(cases)})")
    raise InputError(f"animate {str(folder)!r}: no trajectory.npz with a result.json or summary.json "
                     f"(a 'casmbs simulate' or 'casmbs solve' folder)")


def load_result(folder: Path, problem_path=None):
    """(problem, trajectory, label, formulations) of a result folder (see the module docstring)."""
    from ..design.problem import build_problem, load_problem_module
    from .viewer_pages import load_trajectory

    path = result_file(folder)
    data = json.loads(path.read_text())
    info = data.get("problem")
    name, params = (info.get("name"), info.get("params")) if isinstance(info, dict) else (info, data.get("params"))
    if problem_path is None:
        problem_path = Path(__file__).resolve().parents[2] / "problems" / f"{name}.py"
        if not problem_path.is_file():
            raise InputError(f"animate: the problem file of {name!r} is not {str(problem_path)!r}; give --problem FILE")
    problem = build_problem(load_problem_module(str(problem_path)), **(params or {}))
    traj = load_trajectory(path.parent)
    if "method" in data:
        return problem, traj, f"{data['method']} / {data['formulation']}", [data["formulation"]]
    return problem, traj, "design", None


def _springs(motion, k, m) -> np.ndarray:
    rows = []
    for a, b in motion.decorations["springs"]:
        rows += [motion.node_at(a, k, m), motion.node_at(b, k, m), (np.nan, np.nan)]
    return np.array(rows, dtype=float).reshape(-1, 2)


def _figure(motion, form: str, steps, magnification: float, view=None):
    """(figure, update(i)) drawing frame ``i`` of ``steps``: the mechanism and the history with its cursor;
    the artists are made once and their data set per frame. A spatial motion: :func:`.animate3d.figure3d`
    seen along ``view`` (elevation, azimuth, degrees; None: its default)."""
    if isinstance(motion, Motion3D):
        from .animate3d import VIEW, figure3d
        return figure3d(motion, form, steps, magnification, VIEW if view is None else view)
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    m, deco = magnification, motion.decorations
    pts = np.concatenate([np.concatenate([motion.magnified(k, m), motion.rigid[k]]) for k in steps])
    lo, hi = np.nanmin(pts, axis=0), np.nanmax(pts, axis=0)
    pad = 0.08 * float(np.max(hi - lo)) + 1e-3
    fig, (ax, ax2) = plt.subplots(1, 2, figsize=(10, 5), gridspec_kw={"width_ratios": [1.2, 1]})
    ax.set_xlim(lo[0] - pad, hi[0] + pad)
    ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    pins = np.array([motion.rigid_nodes[n][0] for n in deco["pins"]]).reshape(-1, 2)
    ax.plot(pins[:, 0], pins[:, 1], "k^", ms=9)
    rigid, = ax.plot([], [], "--", color="0.55", lw=1.2, label="rigid reference")
    members, = ax.plot([], [], "-", color="C0", lw=2.5, label=f"members, deformation x{m:g}")
    joints, = ax.plot([], [], "o", mfc="white", mec="C0", ms=6)
    springs, = ax.plot([], [], ":", color="C0")
    deviation, = ax.plot([], [], "-", color="C3", lw=3, label=f"constrained deviation x{m:g}")
    ax.legend(loc="upper right", fontsize=7)
    title = ax.set_title("", fontsize=9)
    move_cursor = measure_panel(ax2, motion, form, steps)
    shown, unit = motion.shown(form)

    def update(i):
        k = steps[i]
        joint_xy = np.array([motion.node_at(n, k, m) for n in deco["hinges"] + deco["masses"]])
        for line, xy in ((rigid, motion.rigid[k]), (members, motion.magnified(k, m)), (joints, joint_xy),
                         (springs, _springs(motion, k, m)), (deviation, vd.deviation_segments(motion, form, k, m))):
            xy = np.asarray(xy, dtype=float).reshape(-1, 2)
            line.set_data(xy[:, 0], xy[:, 1])
        title.set_text(f"{motion.label}, t = {motion.t[k]:.3f} s, {form} = {shown * motion.measures[form][k]:.4f} {unit}")
        move_cursor(k)
        return []

    update(0)
    fig.tight_layout()
    return fig, update


def render(motion, form: str, out: Path, magnification: float = 100.0, max_frames: int = vd.MAX_FRAMES,
           view=None) -> Path:
    """Write the video ``out`` (.mp4 or .gif) of ``motion`` with the constraint history of ``form``
    (``view``: a spatial motion's (elevation, azimuth), degrees)."""
    import matplotlib.pyplot as plt
    from matplotlib import animation

    out = Path(out)
    if out.suffix not in VIDEO:
        raise InputError(f"--out {str(out)!r}: expected a {' or '.join(VIDEO)} file")
    steps = vd.frame_indices(motion, max_frames)
    fig, update = _figure(motion, form, steps, magnification, view)
    anim = animation.FuncAnimation(fig, update, frames=len(steps), blit=False)
    if out.suffix == ".mp4":
        import imageio_ffmpeg
        import matplotlib

        matplotlib.rcParams["animation.ffmpeg_path"] = imageio_ffmpeg.get_ffmpeg_exe()
        writer = animation.FFMpegWriter(fps=vd.FPS, codec="libx264", extra_args=["-pix_fmt", "yuv420p"])
    else:
        writer = animation.PillowWriter(fps=vd.FPS)
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        anim.save(str(out), writer=writer, dpi=DPI)
    except (subprocess.CalledProcessError, OSError) as exc:
        out.unlink(missing_ok=True)
        raise CasmbsError(f"animate: the encoder failed writing {str(out)!r}: {exc}") from None
    finally:
        plt.close(fig)
    return out


def frame_png(motion, form: str, k: int, out: Path, magnification: float = 100.0, view=None) -> Path:
    """One frame (step ``k``) as a PNG, the video's drawing."""
    import matplotlib.pyplot as plt

    fig, _ = _figure(motion, form, [k], magnification, view)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return Path(out)


def parse_view(text) -> tuple | None:
    """``"ELEV,AZIM"`` (degrees) -> (elev, azim); None stays None; InputError naming the value otherwise."""
    if text is None:
        return None
    try:
        elev, azim = (float(x) for x in str(text).split(","))
    except ValueError:
        raise InputError(f"--view: expected ELEVATION,AZIMUTH in degrees (e.g. 25,-60), got {text!r}") from None
    if not (np.isfinite(elev) and np.isfinite(azim)):
        raise InputError(f"--view: expected finite angles, got {text!r}")
    return elev, azim


def animate_folder(folder: Path, out: Path, magnification: float = 100.0, formulation=None,
                   problem_path=None, max_frames: int = vd.MAX_FRAMES, view=None) -> dict:
    """The video (or the .html page) of a result folder; {"out", "frames", "formulation", "label", "dimension"}.
    ``view``: (elevation, azimuth) in degrees of a spatial model's projection."""
    out = Path(out)
    if out.suffix not in FORMATS:
        raise InputError(f"--out {str(out)!r}: expected a {FORMATS_TEXT} file")
    if not (isinstance(max_frames, int) and max_frames >= 2):
        raise InputError(f"--max-frames: expected an integer >= 2, got {max_frames!r}")
    if out.suffix == ".mp4":
        try:
            import imageio_ffmpeg  # noqa: F401
        except ImportError:
            raise InputError("--out .mp4: needs imageio-ffmpeg (pip install 'casmbs[view]'); "
                             "or write a .gif") from None
    if out.suffix == ".html" and not viewer.available():
        raise InputError("--out .html: needs Plotly (pip install plotly); or write a .gif")
    if not (isinstance(magnification, (int, float)) and np.isfinite(magnification) and magnification > 0):
        raise InputError(f"--magnification: expected a number > 0, got {magnification!r}")
    view = parse_view(view) if isinstance(view, str) else view
    problem, traj, label, forms = load_result(folder, problem_path)
    if formulation is not None:
        problem.formulation(formulation)
        forms = [formulation]
    motion = motion_builder(problem.model)(problem, traj, label, forms=forms)
    if not motion.measures:
        raise InputError(f"animate {str(folder)!r}: no formulation with constraint instants to show")
    form = formulation or next(iter(motion.measures))
    info = {"out": out, "frames": len(vd.frame_indices(motion, max_frames)), "formulation": form, "label": label,
            "dimension": 3 if isinstance(motion, Motion3D) else 2}
    if out.suffix == ".html":
        from .viewer_pages import write_motion_page
        write_motion_page(out, problem, traj, label, magnification, forms=[form])
        return info
    render(motion, form, out, magnification, max_frames, view)
    return info
