"""Plots of the results (matplotlib, Agg). Computing lives elsewhere; these only draw.

The ``plot_*`` functions draw on given axes, or on new pyplot figures (``result.plot()`` in
a notebook). Figures drawn only to be saved (the replay's Campbell PNG) are made with
:func:`figure_axes`: a ``matplotlib.figure.Figure`` on the Agg canvas, without importing
pyplot and its backend machinery.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

TYPE_COLOURS = {
    "in-phase": "tab:blue",
    "sequentially-phased": "tab:orange",
    "counter-phased": "tab:green",
    "planet": "tab:red",
}


def _pyplot():
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def figure_axes(figsize: tuple[float, float], nrows: int = 1, ncols: int = 1, **kwargs):
    """Axes of a new figure on the Agg canvas, outside pyplot (nothing to close, no pyplot import)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    return fig.subplots(nrows, ncols, **kwargs)


def plot_modes(modal, ax=None, max_frequency_hz: float | None = None):
    """Natural frequencies as stems, coloured by mode type, height = multiplicity."""
    plt = _pyplot()
    if ax is None:
        _, ax = plt.subplots(figsize=(9, 3.5))
    for g in modal.groups:
        if max_frequency_hz and g.frequency_hz > max_frequency_hz:
            continue
        ax.vlines(g.frequency_hz, 0, g.multiplicity, colors=TYPE_COLOURS.get(g.type, "k"), lw=2)
    for t, c in TYPE_COLOURS.items():
        ax.plot([], [], color=c, lw=2, label=t)
    ax.set_xlabel("natural frequency [Hz]")
    ax.set_ylabel("multiplicity")
    ax.set_ylim(0, 2.5)
    ax.legend(fontsize=8, ncol=4, loc="upper right")
    ax.set_title(f"{modal.assembly.gearset.name}: elastic modes")
    return ax


def _stagger_label(stagger: float) -> str:
    for value, text in ((0.0, "0"), (np.pi / 2, "π/2"), (np.pi, "π"), (3 * np.pi / 2, "3π/2")):
        if abs(np.mod(stagger, 2 * np.pi) - value) < 1e-9:
            return f"γ_stg = {text}"
    return f"γ_stg = {stagger:.3g} rad"


def plot_forced_response(response, axes=None, label: str | None = None, resonances=None):
    """Paper Figs. 6-7 layout: s-p and r-p meshes, left and right sides, planet 1.

    All planets of a side carry equal maxima for equally spaced planets; the other planets
    are drawn as thin lines so that any difference (unequal spacing) shows.
    """
    plt = _pyplot()
    if axes is None:
        _, axes = plt.subplots(2, 2, figsize=(11, 7), sharex=True)
    f = response.mesh_frequency_hz
    label = label or _stagger_label(response.excitation.stagger)
    for row, kind in enumerate(("sun-planet", "ring-planet")):
        for col, side in enumerate(("left", "right")):
            ax = axes[row][col]
            names = [n for n in response.mesh_names if n.startswith(kind) and n.endswith(side)]
            line = ax.plot(f, response.curve(names[0]), lw=1.4, label=label)[0]
            for other in names[1:]:
                ax.plot(f, response.curve(other), lw=0.5, color=line.get_color(), alpha=0.6)
            short = "s-p" if kind == "sun-planet" else "r-p"
            ax.set_title(f"({short}) meshes, {side} side")
            ax.set_ylabel("max dynamic mesh force [N]")
            ax.grid(alpha=0.3)
            if row == 1:
                ax.set_xlabel("mesh frequency ω_m [Hz]")
    if resonances:
        _label_resonances(axes, response, resonances)
    axes[0][0].legend(fontsize=8)
    return axes


def _label_resonances(axes, response, resonances):
    f = response.mesh_frequency_hz
    for r in resonances:
        fm = r.critical_mesh_frequency_hz
        if not f[0] <= fm <= f[-1]:
            continue
        i = int(np.argmin(np.abs(f - fm)))
        for row in axes:
            for ax in row:
                ax.axvline(fm, color="0.8", lw=0.5, zorder=0)
        axes[0][0].annotate(
            f"{r.frequency_hz:.0f} (l={r.harmonic})", (fm, response.peak[i].max()), fontsize=6, rotation=90, va="bottom"
        )


def plot_campbell(campbell, ax=None, path_rpm=None, path_hz=None):
    """Campbell (interference) diagram: modes, harmonic lines, crossings, operating path."""
    plt = _pyplot()
    if ax is None:
        _, ax = plt.subplots(figsize=(9, 6))
    rpm = campbell.speed_rpm
    top = 0.0
    for l in range(1, campbell.harmonics + 1):
        y = l * campbell.mesh_frequency_hz
        ax.plot(rpm, y, color="0.3", lw=1)
        ax.annotate(f"{l}×", (rpm[-1], y[-1]), fontsize=8)
        top = max(top, float(y[-1]))
    shown = set()
    for r in campbell.resonances:
        colour = TYPE_COLOURS.get(r.type, "k")
        if r.group not in shown:
            ax.axhline(r.frequency_hz, color=colour, lw=0.6, alpha=0.7)
            shown.add(r.group)
        speed = campbell.crossing_speed_rpm(r)
        if rpm[0] <= speed <= rpm[-1]:
            ax.plot(speed, r.frequency_hz, "o", color=colour, ms=5)
    if path_rpm is not None and path_hz is not None:
        ax.plot(path_rpm, path_hz, color="tab:purple", lw=2, label="operating path (1× mesh)")
        ax.legend(fontsize=8)
    for t, c in TYPE_COLOURS.items():
        ax.plot([], [], color=c, label=t)
    ax.set_ylim(0, top)
    ax.set_xlim(rpm[0], rpm[-1])
    ax.set_xlabel(f"{campbell.member} speed [rpm]")
    ax.set_ylabel("frequency [Hz]")
    ax.set_title("Campbell diagram: excited modes and mesh harmonics")
    ax.legend(fontsize=7, loc="upper left")
    return ax


def plot_waterfall(mesh_frequency_hz, frequency_hz, amplitude, unit: str, pairs=(), harmonics: int = 0, title: str = "", ax=None):
    """A measured waterfall (rows of mesh frequency, columns of frequency, amplitude in dB re 1
    ``unit``) with the predicted Campbell lines over it: the mesh harmonics l f_m (dashed) and the
    natural frequency of each excited mode (``pairs``: dicts with frequency_hz, harmonic, mode_type,
    expected), marked where its harmonic crosses it."""
    plt = _pyplot()
    if ax is None:
        _, ax = plt.subplots(figsize=(9, 6))
    f_m = np.asarray(mesh_frequency_hz, float)
    f = np.asarray(frequency_hz, float)
    a = np.asarray(amplitude, float)
    if f_m.size and f.size:
        with np.errstate(divide="ignore"):
            db = 20 * np.log10(np.maximum(a, np.finfo(float).tiny))
        finite = db[np.isfinite(db)]
        top = float(finite.max()) if finite.size else 0.0
        step = float(np.median(np.diff(f_m))) if f_m.size > 1 else 1.0
        extent = (f[0], f[-1], f_m[0] - step / 2, f_m[-1] + step / 2)
        image = ax.imshow(db, origin="lower", aspect="auto", extent=extent, cmap="viridis", vmin=top - 60, vmax=top)
        ax.figure.colorbar(image, ax=ax, label=f"amplitude [dB re 1 {unit}]")
        y = np.array([extent[2], extent[3]])
        for l in range(1, harmonics + 1):
            ax.plot(l * y, y, color="w", lw=0.8, ls="--", alpha=0.8)
            ax.annotate(f"{l}×", (min(l * y[1], f[-1]), min(y[1], f[-1] / l)), color="w", fontsize=8)
        shown = set()
        for p in pairs:
            if not p.get("expected") or not f[0] <= p["frequency_hz"] <= f[-1]:
                continue
            colour = TYPE_COLOURS.get(p["mode_type"], "k")
            if p["frequency_hz"] not in shown:
                ax.axvline(p["frequency_hz"], color=colour, lw=0.7, alpha=0.8)
                shown.add(p["frequency_hz"])
            critical = p["frequency_hz"] / p["harmonic"]
            if y[0] <= critical <= y[1]:
                ax.plot(p["frequency_hz"], critical, "o", mfc="none", mec=colour, ms=7)
        ax.set_xlim(f[0], f[-1])
        ax.set_ylim(y[0], y[1])
    for t, c in TYPE_COLOURS.items():
        ax.plot([], [], color=c, label=t)
    ax.legend(fontsize=7, loc="upper left")
    ax.set_xlabel("frequency [Hz]")
    ax.set_ylabel("mesh frequency [Hz]")
    ax.set_title(title or "measured waterfall and the predicted Campbell lines")
    return ax


def save_figure(ax_or_axes, path) -> None:
    axes = np.atleast_1d(ax_or_axes).ravel()
    fig = axes[0].figure
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    if getattr(fig.canvas, "manager", None) is not None:  # a pyplot figure (figure_axes' have none)
        _pyplot().close(fig)


@dataclass
class CampbellMark:
    """One resonance as plot_campbell draws it: its mode line and its crossing."""

    type: str
    group: int
    frequency_hz: float
    speed_rpm: float  # where its harmonic line crosses it


@dataclass
class CampbellLines:
    """What plot_campbell draws of a CampbellResult, as plain data (arrays, numbers, text), which
    viz.png_process sends to the child process that draws the replay's Campbell PNG."""

    member: str
    speed_rpm: np.ndarray
    mesh_frequency_hz: np.ndarray
    harmonics: int
    resonances: list[CampbellMark]

    @classmethod
    def of(cls, campbell, resonances=None) -> CampbellLines:
        """From a model.gearset_model.CampbellResult; ``resonances``: these instead of its own."""
        marks = [
            CampbellMark(str(r.type), int(r.group), float(r.frequency_hz), float(campbell.crossing_speed_rpm(r)))
            for r in (campbell.resonances if resonances is None else resonances)
        ]
        speed, f_m = np.asarray(campbell.speed_rpm), np.asarray(campbell.mesh_frequency_hz)
        return cls(campbell.member, speed, f_m, int(campbell.harmonics), marks)

    def crossing_speed_rpm(self, mark: CampbellMark) -> float:
        return mark.speed_rpm


def campbell_png(path, campbell, path_rpm=None, path_hz=None, ylim=None) -> None:
    """A Campbell diagram (a CampbellResult or CampbellLines) with an operating path, as a PNG
    file drawn outside pyplot; ``ylim``: the frequency axis' (bottom, top)."""
    ax = plot_campbell(campbell, ax=figure_axes((9, 6)), path_rpm=path_rpm, path_hz=path_hz)
    if ylim is not None:
        ax.set_ylim(*ylim)
    save_figure(ax, path)
