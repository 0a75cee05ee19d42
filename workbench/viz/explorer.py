"""An ipywidgets explorer: controls for cycle, battery, SoC window, levels and recuperation;
the optimiser re-runs and the figures update in place. For JupyterLab, not for papermill."""

from __future__ import annotations

from html import escape

import ipywidgets as W

from ..models.cycle import DriveCycle
from ..models.vehicle import Vehicle
from ..solvers.optimize import optimize
from ..solvers.resolution import default_level_current_a
from ..solvers.settings import Settings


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
        self.figure = None        # a plotly FigureWidget, updated in place
        self.figure_box = W.VBox()
        self.result = None
        for w in (self.cycle, self.battery, self.window, self.levels, self.recuperation):
            w.observe(lambda change: self.update(), names="value")
        controls = W.VBox([self.cycle, self.battery, self.window, self.levels, self.recuperation, self.status])
        self.widget = W.VBox([controls, self.figure_box])

    def settings(self) -> Settings:
        lo, hi = self.window.value
        return Settings(step_s=self.step_s, soc_min=lo, soc_max=hi, level_current_a=float(self.levels.value),
                        recuperation_share=float(self.recuperation.value))

    def update(self):
        """Optimise with the controls' values and redraw the figure in place; an error (a cycle the
        vehicle cannot drive, an infeasible window) is shown instead of the figure, which is hidden
        so that no result is left on screen that the controls do not describe."""
        vehicle = self.vehicle.with_battery_strings(float(self.battery.value))
        self.status.value = "<i>optimising ...</i>"
        try:
            r = optimize(vehicle, self.cycle.value, self.settings())
        except Exception as e:  # shown to the user, the explorer stays usable
            self.result = None
            self.figure_box.children = ()
            self.status.value = f"<b style='color:#b00'>{type(e).__name__}: {escape(str(e))}</b>"
            return None
        self.result = r
        ref = r.reference["conventional_best_gear_co2_g_per_km"]
        saving = "" if ref is None else f", {100 * (1 - r.co2_g_per_km / ref):.1f} % below the conventional car ({ref:.1f} g/km)"
        est = "" if r.error_estimate_g_per_km is None else f" &plusmn; {r.error_estimate_g_per_km:.2f}"
        self.status.value = (f"<b>{r.co2_g_per_km:.2f}{est} g CO2/km</b>{saving}; {r.settings.soc_levels} levels "
                             f"({r.counts['level_current_a']:.2f} A per level), solved in {r.runtime_s:.2f} s "
                             f"({r.counts['transitions_evaluated']:,} transitions)")
        self._draw(self._plots.result_figure(r))
        return r

    def _draw(self, new):
        """The first figure becomes a FigureWidget; later ones update its traces and layout in
        place (same traces: new data; a different set, say a mode that now occurs: new traces)."""
        import plotly.graph_objects as go

        new.update_layout(height=800)
        if self.figure is None:
            self.figure = go.FigureWidget(new)
        else:
            with self.figure.batch_update():
                if [t.name for t in self.figure.data] == [t.name for t in new.data]:
                    for old, trace in zip(self.figure.data, new.data):
                        old.update(trace.to_plotly_json(), overwrite=True)
                else:
                    self.figure.data = ()
                    self.figure.add_traces(list(new.data))
                self.figure.layout.update(new.layout.to_plotly_json(), overwrite=True)
        self.figure_box.children = (self.figure,)


def explorer(**kwargs) -> W.Widget:
    e = Explorer(**kwargs)
    e.update()
    return e.widget
