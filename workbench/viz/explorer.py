"""ipywidgets explorers: controls for cycle, battery, SoC window, levels and recuperation (the
optimum, notebook 04) or for the horizon and preview of the predictive controller (notebook 07);
the computation re-runs and the figure is redrawn. For JupyterLab, not for papermill.

The figure is a plotly mime bundle in an ``ipywidgets.Output`` (``FigureArea``), which
JupyterLab's plotly extension draws, not a ``go.FigureWidget``: anywidget gives a widget's
JavaScript module 2 s of wall-clock time to load and then drops every message to the widget, and
FigureWidget's module (a second copy of plotly.js, 5 MB) sends its traces in such a message: on a
busy page or machine its figure stays an empty grid."""

from __future__ import annotations

import dataclasses

from html import escape

import ipywidgets as W

from ..models.cycle import DriveCycle
from ..models.vehicle import Vehicle
from ..solvers.optimize import optimize
from ..solvers.result import with_error_bar
from ..solvers.resolution import default_level_current_a
from ..solvers.settings import Settings


# the CSS classes of an explorer and of its figure area (the browser test finds them by these)
EXPLORER_CLASS = "workbench-explorer"
FIGURE_CLASS = "workbench-explorer-figure"


class FigureArea:
    """Where an explorer draws: ``show(fig)`` replaces the figure, ``clear()`` removes it.
    ``widget`` is the ``ipywidgets.Output`` to put into a layout; ``figure`` the figure shown
    (a ``go.Figure``) or None."""

    def __init__(self):
        self.widget = W.Output()
        self.widget.add_class(FIGURE_CLASS)
        self.figure = None

    def show(self, fig):
        from .plots import mime_bundle

        self.figure = fig
        # set as the widget's state (what Output.append_display_data does), so it needs no kernel
        # context manager and works the same from a callback, a test or a cell
        self.widget.outputs = ({"output_type": "display_data", "data": mime_bundle(fig), "metadata": {}},)

    def clear(self):
        self.figure = None
        self.widget.outputs = ()


def _computed(owner, doing: str, compute):
    """``compute()``, or None with its error in red on ``owner``'s status line and its figure cleared
    (the explorer stays usable); ``doing`` is shown while it runs."""
    owner.status.value = f"<i>{doing} ...</i>"
    try:
        return compute()
    except Exception as e:  # shown to the user, the explorer stays usable
        owner.result = None
        owner.area.clear()
        owner.status.value = f"<b style='color:#b00'>{type(e).__name__}: {escape(str(e))}</b>"
        return None


class Explorer:
    """``Explorer().widget`` shows it; ``update()`` re-runs with the controls' values."""

    def __init__(self, vehicle: str | Vehicle = "hybrid_wagon_cng", cycle: str = "NEDC", level_current_a: float | None = None,
                 step_s: float = 0.5):
        from . import plots

        self._plots = plots
        self.vehicle = vehicle if isinstance(vehicle, Vehicle) else Vehicle.load(vehicle)
        self.step_s = step_s
        style = dict(description_width="150px")
        lay = W.Layout(width="420px")
        self.cycle = W.Dropdown(options=DriveCycle.names(), value=cycle, description="cycle", style=style, layout=lay)
        self.battery = W.FloatLogSlider(value=1.0, base=2, min=-2, max=3, step=0.5, description="battery capacity x",
                                        style=style, layout=lay, continuous_update=False)
        self.window = W.FloatRangeSlider(value=(0.55, 0.65), min=0.2, max=0.9, step=0.01, description="SoC window",
                                         style=style, layout=lay, continuous_update=False)
        default = default_level_current_a(self.vehicle)
        self.levels = W.FloatSlider(value=level_current_a or round(default, 1), min=1.0, max=32.0, step=0.5,
                                    description="level current [A]", style=style, layout=lay, continuous_update=False,
                                    tooltip="the battery current of one SoC level per step (eq. 4.1); the levels follow")
        self.recuperation = W.FloatSlider(value=self.vehicle.recuperation_share, min=0.0, max=1.0, step=0.05,
                                          description="recuperation share", style=style, layout=lay,
                                          continuous_update=False)
        self.status = W.HTML()
        self.area = FigureArea()
        self.result = None
        for w in (self.cycle, self.battery, self.window, self.levels, self.recuperation):
            w.observe(lambda change: self.update(), names="value")
        controls = W.VBox([self.cycle, self.battery, self.window, self.levels, self.recuperation, self.status])
        self.widget = W.VBox([controls, self.area.widget])
        self.widget.add_class(EXPLORER_CLASS)

    @property
    def figure(self):
        """The figure on screen (a ``go.Figure``), None while an error is shown."""
        return self.area.figure

    def settings(self) -> Settings:
        lo, hi = self.window.value
        return Settings(step_s=self.step_s, soc_min=lo, soc_max=hi, level_current_a=float(self.levels.value))

    def update(self):
        """Optimise with the controls' values and redraw the figure in place; an error (a cycle the
        vehicle cannot drive, an infeasible window) is shown instead of the figure, which is hidden
        so that no result is left on screen that the controls do not describe."""
        vehicle = dataclasses.replace(self.vehicle.with_battery_strings(float(self.battery.value)),
                                      recuperation_share=float(self.recuperation.value))  # the vehicle's physics
        r = _computed(self, "optimising", lambda: optimize(vehicle, self.cycle.value, self.settings()))
        if r is None:
            return None
        self.result = r
        ref = r.reference["conventional_best_gear_co2_g_per_km"]
        saving = "" if ref is None else f", {100 * (1 - r.co2_g_per_km / ref):.1f} % below the conventional car ({ref:.1f} g/km)"
        self.status.value = (f"<b>{with_error_bar(r.co2_g_per_km, r.error_estimate_g_per_km, 'g CO2/km', html=True)}</b>{saving}; {r.settings.soc_levels} levels "
                             f"({r.counts['level_current_a']:.2f} A per level), solved in {r.runtime_s:.2f} s "
                             f"({r.counts['transitions_evaluated']:,} transitions)")
        self._draw(self._plots.result_figure(r))
        return r

    def _draw(self, new):
        new.update_layout(height=800)
        self.area.show(new)


def explorer(**kwargs) -> W.Widget:
    e = Explorer(**kwargs)
    e.update()
    return e.widget


class PreviewExplorer:
    """Notebook 07: the predictive controller (workbench.control.Predictive) at a chosen horizon
    and preview, simulated on ``cycle``, its SoC drawn against the DP's (``dp``, a result of
    workbench.optimize); the status line gives its SoC-corrected g/km at ``price_g_per_soc``."""

    HORIZONS_S = (0, 5, 10, 20, 40, 60, 120, 300)

    def __init__(self, vehicle, cycle, dp, price_g_per_soc: float, noise_mps: float = 2.0, seed: int = 0,
                 horizon_s: float = 20):
        self.vehicle, self.cycle, self.dp = vehicle, cycle, dp
        self.price_g_per_soc, self.noise_mps, self.seed = float(price_g_per_soc), float(noise_mps), int(seed)
        self.horizon = W.SelectionSlider(options=list(self.HORIZONS_S), value=horizon_s, description="horizon [s]")
        self.preview = W.ToggleButtons(options=["perfect", "smoothed", "noisy"], description="preview")
        self.status = W.HTML()
        self.area = FigureArea()
        self.result = None
        self.horizon.observe(lambda change: self.update(), names="value")
        self.preview.observe(lambda change: self.update(), names="value")
        self.widget = W.VBox([W.HBox([self.horizon, self.preview]), self.status, self.area.widget])
        self.widget.add_class(EXPLORER_CLASS)

    @property
    def figure(self):
        return self.area.figure

    def update(self):
        """Simulate the controller with the controls' values and redraw; an error is shown instead
        of the figure."""
        import plotly.graph_objects as go

        from ..control import Predictive, simulate, soc_corrected_g_per_km

        def run():
            st = Predictive(horizon_s=float(self.horizon.value), preview=self.preview.value, noise_mps=self.noise_mps,
                            seed=self.seed, price_g_per_soc=self.price_g_per_soc)
            return st, simulate(self.vehicle, self.cycle, st, with_reference=False)

        done = _computed(self, "simulating", run)
        if done is None:
            return None
        st, r = done
        self.result = r
        fig = go.Figure(layout=dict(title="SoC: the DP and the predictive controller", height=420,
                                    xaxis_title="time [s]", yaxis_title="SoC", template="plotly_white"))
        fig.add_scatter(x=self.dp.time_s, y=self.dp.soc[:-1], name="DP")
        fig.add_scatter(x=r.time_s, y=r.soc[:-1], name=f"predictive, {self.horizon.value} s, {self.preview.value}")
        self.area.show(fig)
        self.status.value = (f"<b>{soc_corrected_g_per_km(r, self.price_g_per_soc):.2f} g/km</b> (SoC-corrected; the DP "
                             f"{self.dp.co2_g_per_km:.2f}), {st.plans} plans")
        return r


def preview_explorer(vehicle, cycle, dp, price_g_per_soc: float, noise_mps: float = 2.0, seed: int = 0) -> W.Widget:
    """The widget of a ``PreviewExplorer``, drawn once."""
    e = PreviewExplorer(vehicle, cycle, dp, price_g_per_soc, noise_mps, seed)
    e.update()
    return e.widget
