"""The studio's page (NiceGUI): the design view, compare, save and export, and the live view.

Each browser tab has its own copy of the config. Every change goes through
:class:`~upright.studio.workspace.Workspace` (``upright check``'s validation and messages) and
:func:`~upright.studio.workspace.evaluate` (the library's run and margins); the newest change
wins while one is being computed, so a slider dragged fast never queues stale work."""

from __future__ import annotations

import asyncio
import io
import json
import math
import tempfile
import time
import zipfile
from pathlib import Path
from typing import Any

from nicegui import app, run, ui

from upright.errors import UprightError
from upright.studio import charts
from upright.studio.live import LiveRun, Pad, SerialFollower
from upright.studio.workspace import Control, Workspace, evaluate

__all__ = ["build"]

ROBOT_JS = r"""
<script>
window.uprightFrames = 0;
window.uprightRobot = {
  data: null, start: 0, live: null,
  set(d) { this.data = d; this.start = performance.now(); },
  draw() {
    window.uprightFrames += 1;
    const c = document.getElementById('robot-canvas');
    if (c) {
      const g = c.getContext('2d'); const W = c.width, H = c.height;
      g.clearRect(0, 0, W, H);
      let x = 0, th = 0, t = 0, h = 0.15, r = 0;
      const d = this.data;
      if (this.live !== null) { th = this.live.tilt; h = this.live.height; r = this.live.r; }
      else if (d && d.t.length) {
        const T = d.t[d.t.length - 1];
        t = ((performance.now() - this.start) / 1000) % (T + 1);
        let i = 0; while (i < d.t.length - 1 && d.t[i] < t) i++;
        x = d.x[i] || 0; th = (d.tilt_deg[i] || 0) * Math.PI / 180; h = d.height; r = d.r;
      }
      const s = 0.35 * H / Math.max(2 * h, 0.1);
      const ground = H - 12, cx = W / 2 + Math.max(-W / 2 + 20, Math.min(W / 2 - 20, x * s));
      g.strokeStyle = '#888'; g.beginPath(); g.moveTo(0, ground); g.lineTo(W, ground); g.stroke();
      const ay = ground - Math.max(r * s, 6);
      g.fillStyle = '#1f77b4';
      if (r > 0) { g.beginPath(); g.arc(cx, ay, r * s, 0, 2 * Math.PI); g.fill(); }
      else { g.fillRect(cx - 18, ay - 6, 36, 12); }
      const tx = cx + 2 * h * s * Math.sin(th), ty = ay - 2 * h * s * Math.cos(th);
      g.strokeStyle = '#d62728'; g.lineWidth = 5; g.beginPath(); g.moveTo(cx, ay);
      g.lineTo(tx, ty); g.stroke(); g.lineWidth = 1;
      g.fillStyle = '#333'; g.font = '11px sans-serif';
      g.fillText((this.live !== null ? 'live ' : 't = ' + t.toFixed(2) + ' s  ') +
                 'tilt ' + (th * 180 / Math.PI).toFixed(1) + '°', 6, 14);
    }
    requestAnimationFrame(() => this.draw());
  }
};
requestAnimationFrame(() => window.uprightRobot.draw());
</script>
"""


def _chart(testid: str, height: str = "h-72") -> Any:
    """An empty ECharts plot, found by tests as ``data-testid``."""
    return ui.echart({}).classes(height).props(f'data-testid="{testid}"')


def _margins_table(testid: str) -> Any:
    """The table :func:`margin_rows` fills."""
    return ui.table(columns=[{"name": n, "label": n, "field": n, "align": "left"}
                             for n in ("margin", "value", "required", "met")],
                    rows=[]).props(f'dense flat data-testid="{testid}"')


class _Slider(ui.slider):
    """A slider whose moves the server does not echo back: an echo of a value already left
    behind snaps the thumb back while it is dragged (or stepped by the keyboard) fast."""

    LOOPBACK = False


def _fmt(value: Any, digits: int = 3, unit: str = "") -> str:
    if value is None:
        return "none"
    if isinstance(value, float) and not math.isfinite(value):
        return "∞"
    return f"{value:.{digits}g}{unit}"


def margin_rows(view: dict[str, Any]) -> list[dict[str, str]]:
    """The margins of the loop the robot runs, each beside ``design --require``'s default
    requirement and whether it is met."""
    m, req = view["margins"], view["requirement"]
    if not m["stable"]:
        return [{"margin": "stability", "value": "unstable", "required": "stable", "met": "✗"}]
    down, up, phase, delay = (m["gain_down"], m["gain_up"], m["phase_deg"],
                              m["delay_periods"])
    rows = [
        ("gain, down", _fmt(down), f"≤ {1 / req['gain']:.3g}",
         down is None or down <= 1 / req["gain"]),
        ("gain, up", _fmt(up), f"≥ {req['gain']:.3g}", up is None or up >= req["gain"]),
        ("phase", _fmt(phase, 3, "°"), f"≥ {req['phase']:.3g}°",
         phase is None or phase >= req["phase"]),
        ("delay", (_fmt(None) if m["delay_s"] is None else
                   f"{1e3 * m['delay_s']:.3g} ms, {delay:.3g} periods"),
         f"≥ {req['delay']:.3g} periods", delay is None or delay >= req["delay"]),
        ("disk α", _fmt(m["disk_alpha"]) + ("" if m["disk_gain"] is None else
                                            f" (gain {m['disk_gain'][0]:.3g}–"
                                            f"{m['disk_gain'][1]:.3g}, phase "
                                            f"±{m['disk_phase_deg']:.3g}°)"), "", True)]
    return [{"margin": a, "value": b, "required": c, "met": "✓" if ok else "✗"}
            for a, b, c, ok in rows]


class DesignPage:
    """One tab's design view: controls on the left, the plots on the right."""

    def __init__(self, workspace: Workspace) -> None:
        self.workspace = workspace
        self.view: dict[str, Any] | None = None
        self.pinned: tuple[Workspace, dict[str, Any]] | None = None
        self.version = 0
        self.errors: dict[str, Any] = {}
        self.sliders: dict[str, Any] = {}
        self._slid_to: dict[str, Any] = {}
        self.controls_box: Any = None  # the column the controls are drawn in
        self.state: Any = None  # the element whose data-* the view's numbers are
        self._busy = False
        self._pending: tuple[str, Any] | None = None

    # --- the controls ---
    def controls(self) -> None:
        groups: dict[str, list[Control]] = {}
        for control in self.workspace.controls():
            groups.setdefault(control.table, []).append(control)
        for table, controls in groups.items():
            opened = table in ("robot", "wheeled_robot", "lqr", "estimator")
            with ui.expansion(f"[{table}]", value=opened).classes("w-full").props("dense"):
                for control in controls:
                    self._control(control)

    def rebuild_controls(self) -> None:
        """The controls again, from the document (an identification may add keys)."""
        self.controls_box.clear()
        self.errors.clear()
        self.sliders.clear()
        with self.controls_box:
            self.controls()

    def _control(self, c: Control) -> None:
        tid = c.key.replace(".", "-").replace("[", "-").replace("]", "")
        with ui.column().classes("w-full gap-0"):
            if c.choices is not None:
                value = c.value if c.value in c.choices else str(c.value)
                options = list(dict.fromkeys([*c.choices, value]))
                select = ui.select(options, value=value, label=f"{c.name}",
                                   on_change=lambda e, c=c: self.change(c, e.value))
                select.props(f'dense data-testid="input-{tid}"').classes("w-full")
            else:
                with ui.row().classes("w-full items-center no-wrap gap-1"):
                    number = ui.number(label=f"{c.name} ({c.unit})" if c.unit else c.name,
                                       value=c.value, format="%.6g",
                                       on_change=lambda e, c=c: self.change(c, e.value))
                    number.props(f'dense data-testid="input-{tid}"').classes("w-32")
                    if c.log:
                        slider = _Slider(min=c.low, max=c.high, step=0.01,
                                           value=math.log10(c.value) if c.value > 0 else 0.0)
                        slider.on("update:model-value", lambda e, c=c, n=number: self._slid(
                            c, n, 10 ** float(e.args)), throttle=0.05)
                    else:
                        step = 1.0 if c.integer else (c.high - c.low) / 200
                        slider = _Slider(min=c.low, max=c.high, step=step,
                                           value=float(c.value))
                        slider.on("update:model-value", lambda e, c=c, n=number: self._slid(
                            c, n, float(e.args)), throttle=0.05)
                    slider.props(f'dense data-testid="slider-{tid}"').classes("grow")
                    self.sliders[c.key] = slider
            error = ui.label("").classes("text-negative text-xs").props(
                f'data-testid="error-{tid}"')
            error.set_visibility(False)
            self.errors[c.key] = error

    def _slid(self, c: Control, number: Any, value: float) -> None:
        value = round(value) if c.integer else float(f"{value:.4g}")
        self._slid_to[c.key] = value  # the thumb is where the user put it: not moved back
        number.value = value  # its on_change makes the change

    async def change(self, c: Control, value: Any) -> None:
        if value is None:
            return
        if c.choices is not None and isinstance(self.workspace.value(c.key), int | float):
            value = float(value)
        elif c.integer and isinstance(value, float) and value.is_integer():
            value = int(value)
        slider = self.sliders.get(c.key) if self._slid_to.get(c.key) != value else None
        if slider is not None and isinstance(value, int | float) and math.isfinite(value):
            place = math.log10(value) if c.log and value > 0 else float(value)
            if min(slider.props["min"], slider.props["max"]) <= place <= max(
                    slider.props["min"], slider.props["max"]) and slider.value != place:
                slider.value = place  # a typed value moves the thumb too
        self._pending = (c.key, value)
        self._asked = time.perf_counter()
        if self._busy:
            return  # the computation under way picks it up when it ends
        self._busy = True
        try:
            while self._pending is not None:
                key, value = self._pending
                self._pending = None
                await self._apply(key, value)
        finally:
            self._busy = False

    async def _apply(self, key: str, value: Any) -> None:
        try:
            config = self.workspace.set(key, value)
        except UprightError as error:
            self.errors[key].text = str(error)
            self.errors[key].set_visibility(True)
            self.banner.text = str(error)
            self.banner.set_visibility(True)
            return
        self.errors[key].set_visibility(False)
        self.banner.set_visibility(False)
        view = await run.io_bound(lambda: evaluate(config, "B").as_dict())
        self.show(view)

    # --- the plots ---
    def plots(self) -> None:
        self.banner = ui.label("").classes("text-negative").props('data-testid="banner"')
        self.banner.set_visibility(False)
        with ui.row().classes("w-full items-center gap-2"):
            ui.button("Pin as A", on_click=self.pin).props('data-testid="pin"')
            ui.button("Unpin A", on_click=self.unpin).props('flat data-testid="unpin"')
            ui.button("Save B", on_click=lambda: self.save(False)).props(
                'data-testid="save-b"')
            ui.button("Save A", on_click=lambda: self.save(True)).props(
                'flat data-testid="save-a"')
            ui.button("Export C", on_click=lambda: self.export("c")).props(
                'flat data-testid="export-c"')
            ui.button("Export Arduino", on_click=lambda: self.export("arduino")).props(
                'flat data-testid="export-arduino"')
            ui.button("Monte Carlo (200)", on_click=self.monte_carlo).props(
                'flat data-testid="monte-carlo"')
            ui.button("ROA map", on_click=self.roa).props('flat data-testid="roa"')
        self.progress = ui.linear_progress(value=0, show_value=False).props(
            'data-testid="progress"')
        self.progress.set_visibility(False)
        self.notice = ui.label("").classes("text-sm").props('data-testid="notice"')
        self.study = ui.label("").props('data-testid="study"')
        self.summary = ui.label("").classes("font-mono text-sm").props(
            'data-testid="summary"')
        self.compared = ui.label("").classes("font-mono text-sm").props(
            'data-testid="compared"')
        with ui.grid(columns=2).classes("w-full gap-2"):
            self.poles, self.response, self.bode, self.nyquist = (
                _chart(name) for name in ("poles", "response", "bode", "nyquist"))
        with ui.row().classes("w-full gap-2 no-wrap"):
            self.margins = _margins_table("margins")
            ui.html('<canvas id="robot-canvas" width="360" height="220" '
                    'style="border:1px solid #ddd"></canvas>')

    def show(self, view: dict[str, Any], parts: tuple[str, ...] = ("response", "loop")
             ) -> None:
        """Draw ``view``: the charts of its ``parts`` ("response": the run's and the plant's;
        "loop": the margins' and curves'); the state's version counts whole views."""
        self.view = view
        a = None if self.pinned is None else self.pinned[1]
        drawn = [(self.poles, charts.poles)]
        if "response" in parts:
            drawn.append((self.response, charts.response))
        if "loop" in parts:
            drawn += [(self.bode, charts.bode), (self.nyquist, charts.nyquist)]
        for chart, make in drawn:
            chart.options.clear()
            chart.options.update(make(view, a))
            chart.update()
        if "response" in parts:
            r = view["response"]
            ui.run_javascript(
                "window.uprightRobot.live = null; window.uprightRobot.set(" + json.dumps(
                    {"t": r["t"], "x": r["x"], "tilt_deg": r["tilt_deg"],
                     "height": view["robot"]["height"], "r": view["robot"]["wheel_radius"]})
                + ")")
        if "loop" not in parts:
            self.state.props(f'data-response="{self.version + 1}"')
            return
        self.version += 1
        self.margins.rows = margin_rows(view)
        self.margins.update()
        largest = max(math.hypot(*p) for p in view["closed_poles"])
        run_ = view["run"]
        self.summary.text = (
            f"{view['loop_name']} · K = [{', '.join(f'{k:.3g}' for k in view['gains'])}] · "
            f"largest |z| {largest:.5f} · run: {run_['reason']}, peak tilt "
            f"{run_['peak_tilt_deg']:.2f}°, saturated {run_['saturated_s']:.2f} s")
        self.compared.text = "" if a is None else self._comparison(a, view)
        server = time.perf_counter() - getattr(self, "_asked", time.perf_counter())
        self.state.props(f'data-version="{self.version}" data-response="{self.version}" '
                         f'data-largest="{largest:.9f}" data-server="{server:.4f}" '
                         f'data-gain-up="{view["margins"]["gain_up"]}"')

    @staticmethod
    def _comparison(a: dict[str, Any], b: dict[str, Any]) -> str:
        def one(v: dict[str, Any]) -> str:
            m = v["margins"]
            if not m["stable"]:
                return (f"the loop is unstable (its linearisation), peak tilt "
                        f"{v['run']['peak_tilt_deg']:.2f}° in the run")
            return (f"gain {_fmt(m['gain_down'])}–{_fmt(m['gain_up'])}, phase "
                    f"{_fmt(m['phase_deg'], 3, '°')}, delay {_fmt(m['delay_periods'])} periods, "
                    f"peak tilt {v['run']['peak_tilt_deg']:.2f}°")

        return f"A: {one(a)}  |  B: {one(b)}"

    # --- compare, save, export ---
    def pin(self) -> None:
        if self.view is None:
            return
        self.pinned = (self.workspace.copy(), {**self.view, "label": "A"})
        self.show(self.view)

    def unpin(self) -> None:
        self.pinned = None
        if self.view is not None:
            self.show(self.view)

    def save(self, pinned: bool) -> None:
        if pinned and self.pinned is None:
            self.notice.text = "Save A: pin a design as A first"
            return
        space = self.pinned[0] if pinned and self.pinned is not None else self.workspace
        name = Path(self.workspace.source).stem + ("-A" if pinned else "") + ".toml"
        ui.download.content(space.text(), name, "application/toml")

    def export(self, target: str) -> None:
        from upright.export import export

        try:
            with tempfile.TemporaryDirectory() as folder:
                files = export(self.workspace.config, target, Path(folder) / "export")
                buffer = io.BytesIO()
                with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
                    for path in files:
                        archive.write(path, path.relative_to(Path(folder) / "export"))
        except UprightError as error:
            self.notice.text = str(error)
            return
        self.notice.text = f"exported {len(files)} files for {target}"
        ui.download.content(buffer.getvalue(), f"upright-{target}.zip", "application/zip")

    # --- the quick studies ---
    async def monte_carlo(self) -> None:
        await self._study("monte carlo")

    async def roa(self) -> None:
        await self._study("roa")

    async def _study(self, kind: str) -> None:
        import tomllib

        from upright.robust.monte_carlo import Study, sample_rows
        from upright.robust.summary import summarize

        self.progress.value = 0
        self.progress.set_visibility(True)
        done = [0]
        try:
            data = tomllib.loads(self.workspace.text())
            if kind == "roa":
                from upright.robust.maps import region_of_attraction

                study = Study.from_data(data, source=self.workspace.source)
                cells = 11 * 11

                def work() -> str:
                    grid = region_of_attraction(study, points=11,
                                                progress=lambda k: done.__setitem__(0, done[0]
                                                                                    + k))
                    share = float(grid.survived.mean())
                    return (f"region of attraction: {100 * share:.0f}% of an 11×11 grid of "
                            "initial tilts ±40° and rates ±200°/s recovered")
                total = cells
            else:
                study = Study.from_data(data, source=self.workspace.source, samples=200)
                total = 200

                def work() -> str:
                    rows: list[dict[str, Any]] = []
                    for start in range(0, total, 20):
                        rows += sample_rows(study, start, min(total, start + 20))
                        done[0] = len(rows)
                    columns = {k: [r[k] for r in rows] for k in rows[0]}
                    s = summarize(columns, study)
                    low, high = s["survival_ci95"]
                    return (f"Monte Carlo: {s['survived']} of {s['valid']} robots stayed up "
                            f"({100 * s['survival']:.1f}%, 95% CI {100 * low:.1f}–"
                            f"{100 * high:.1f}%) over the [robust] table's tolerances")
            task = asyncio.ensure_future(run.io_bound(work))
            while not task.done():
                self.progress.value = done[0] / total
                await asyncio.sleep(0.2)
            self.study.text = task.result()
        except UprightError as error:
            self.study.text = str(error)
        finally:
            self.progress.set_visibility(False)


class LivePage:
    """The live view: a simulated run started from the page, or a log being written, followed
    at 10 Hz; the drive pad's commands to the run's UDP port."""

    def __init__(self, design: DesignPage) -> None:
        self.design = design
        self.live: LiveRun | None = None
        self.pad: Pad | None = None
        self.command = [0.0, 0.0]
        self.track: list[list[float]] = []
        self.limits = (0.5, 2.0)
        self.height = float(design.workspace.config.robot.com_height)
        self.pending: Any = None
        self.shown = False  # whether the Live tab is the one shown (the arrows drive then)

    def build(self) -> None:
        with ui.row().classes("items-center gap-2"):
            self.which = ui.select(
                {"page": "this page's config",
                 "turning": "the turning robot (upright init --robot turning)"},
                value="page" if self.design.workspace.config.turning else "turning",
                label="robot").classes("w-80").props('data-testid="live-robot"')
            ui.button("Start upright run --sim", on_click=self.start).props(
                'data-testid="live-start"')
            self.virtual = ui.checkbox("--virtual (faster than real time)").props(
                'data-testid="live-virtual"')
            duration = self.design.workspace.config.scenario.duration
            self.duration = ui.number("--duration (s)", value=duration, min=0.1,
                                      format="%.4g").classes("w-28").props(
                'dense data-testid="live-duration"')
            ui.button("Stop", on_click=self.stop).props('flat data-testid="live-stop"')
            self.path = ui.input("or follow a telemetry log (.uplog)").classes("w-96").props(
                'data-testid="live-path"')
            ui.button("Follow", on_click=self.follow).props('flat data-testid="live-follow"')
        with ui.row().classes("items-center gap-2"):
            self.serial_port = ui.input("or the sketch's serial port (/dev/ttyACM0, COM3)"
                                        ).classes("w-96").props('data-testid="live-serial"')
            self.baud = ui.number("baud", value=115200, format="%d").classes("w-28").props(
                'dense data-testid="live-baud"')
            ui.button("Attach", on_click=self.attach).props('flat data-testid="live-attach"')
        with ui.row().classes("items-center gap-2"):
            ui.button("Send the design's gains to the run…", on_click=self.offer).props(
                'data-testid="live-gains"')
            self.ramp = ui.number("over (s)", value=0.5, min=0.01, max=10.0,
                                  format="%.3g").classes("w-24").props(
                'dense data-testid="live-ramp"')
            self.retuned = ui.label("").classes("text-sm").props('data-testid="live-retuned"')
        with ui.dialog() as self.dialog, ui.card().classes("w-[40rem]"):
            ui.label("Send these gains to the running loop?").classes("text-lg")
            self.offered = ui.label("").classes("font-mono text-xs").props(
                'data-testid="gains-offered"')
            self.offered_margins = _margins_table("gains-margins")
            with ui.row():
                ui.button("Send", on_click=self.send_gains).props('data-testid="gains-send"')
                ui.button("Cancel", on_click=self.dialog.close).props("flat")
        self.status = ui.label("not attached").props('data-testid="live-status"')
        self.source = ui.label("").classes("text-xs font-mono").props(
            'data-testid="live-source"')
        with ui.grid(columns=2).classes("w-full gap-2"):
            self.tilt, self.duty, self.top, self.innovations = (
                _chart(f"live-{name}", "h-60") for name in ("tilt", "duty", "top",
                                                            "innovations"))
            with ui.column().classes("items-center"):
                ui.label("drive pad (or the arrow keys)")
                ui.joystick(color="#1f77b4", size=60, on_move=self.moved,
                            on_end=lambda: self.set_command(0.0, 0.0)).classes(
                    "w-48 h-48 bg-slate-100").props('data-testid="pad"')
                with ui.row():
                    for label, v, w in (("◀", 0, 1), ("▲", 1, 0), ("▼", -1, 0), ("▶", 0, -1),
                                        ("■", 0, 0)):
                        ui.button(label, on_click=lambda v=v, w=w: self.set_command(
                            v * self.limits[0], w * self.limits[1])).props(
                            f'dense data-testid="pad-{label}"')
        ui.keyboard(on_key=self.key)
        ui.timer(0.1, self.tick)

    def moved(self, event: Any) -> None:
        self.set_command(float(event.y or 0.0) * self.limits[0],
                         -float(event.x or 0.0) * self.limits[1])

    def key(self, event: Any) -> None:
        names = {"ArrowUp": (1, 0), "ArrowDown": (-1, 0), "ArrowLeft": (0, 1),
                 "ArrowRight": (0, -1)}
        name = str(event.key)
        if name in names and self.shown:  # not the arrows that step a slider in Design
            v, w = names[name] if event.action.keydown else (0, 0)
            self.set_command(v * self.limits[0], w * self.limits[1])

    def set_command(self, speed: float, yaw_rate: float) -> None:
        self.command = [speed, yaw_rate]
        if self.pad is not None:
            self.pad.send(speed, yaw_rate)

    async def start(self) -> None:
        self.stop()
        if self.which.value == "turning":  # upright init --robot turning's config
            from upright.app.template import config_template

            text = config_template("turning")
            config = Workspace(text, "turning.toml").config
        else:
            text, config = self.design.workspace.text(), self.design.workspace.config
        self.height = float(config.robot.com_height)
        limits = config.drive_limits() if config.turning else None
        if limits is not None:
            self.limits = (float(getattr(limits, "max_speed", 0.5)),
                           float(getattr(limits, "max_yaw_rate", 2.0)))
        self.status.text = "starting upright run --sim …"
        virtual = bool(self.virtual.value)
        duration = float(self.duration.value) if self.duration.value else None
        try:
            self.live = await run.io_bound(lambda: LiveRun.start(text, virtual=virtual,
                                                                 duration=duration))
        except UprightError as error:
            self.status.text = str(error)
            return
        assert self.live.udp_port is not None
        self.pad = Pad(self.live.udp_port)
        self.track = []
        self.source.text = (f"upright run --sim{' --virtual' if virtual else ''} · log "
                            f"{self.live.follower.path} · commands udp://127.0.0.1:"
                            f"{self.live.udp_port}")

    def _gains(self) -> tuple[Any, str | None]:
        """The page's design's gains for the running loop, or why there are none to send."""
        live = self.live
        if live is not None and isinstance(live.follower, SerialFollower):
            return self._sketch_gains()
        if live is None or not live.running or self.pad is None:
            return None, "start a run from this page first"
        if live.config_text is None or self.which.value != "page":
            return None, ("the run is not this page's design: start it with the robot "
                          "\"this page's config\"")
        config = self.design.workspace.config
        running = Workspace(live.config_text, "run").config
        if running.robot.parameters != config.robot.parameters:
            return None, ("the robot changed since the run started: a running loop takes "
                          "new weights' gains, not a new robot")
        from upright.control.retune import retunable

        block = retunable(config.controller("lqr"))
        if block is None:
            return None, "this controller takes no new gains while it runs"
        return block.K, None

    def offer(self) -> None:
        """Show the design's margins and gains first; they are sent only on "Send"."""
        K, why = self._gains()
        if why is not None:
            self.retuned.text = why
            return
        self.pending = K
        self.offered.text = "K = " + "; ".join(
            "[" + ", ".join(f"{k:.4g}" for k in row) + "]" for row in K)
        if self.design.view is not None:
            self.offered_margins.rows = margin_rows(self.design.view)
            self.offered_margins.update()
        self.dialog.open()

    def _sketch_gains(self) -> tuple[Any, str | None]:
        """The gains the page's design exports (what the sketch's law runs): for its
        ``gains`` line."""
        from upright.export import exported_estimator
        from upright.export.record import design_record

        config = self.design.workspace.config
        if config.turning:
            return None, "the turning robot's sketch takes no gains line (it has twelve)"
        try:
            record = design_record(config, "lqr", exported_estimator(config, "arduino", None))
        except UprightError as error:
            return None, str(error)
        return [record["controller"]["K"]], None

    def send_gains(self) -> None:
        self.dialog.close()
        live = self.live
        if live is not None and isinstance(live.follower, SerialFollower) and self.pending:
            line = "gains " + " ".join(f"{k:.6g}" for k in self.pending[0]) + "\n"
            try:
                live.follower.send(line.encode())
            except UprightError as error:
                self.retuned.text = str(error)
                return
            self.retuned.text = (f"sent '{line.strip()}' (a sketch exported with --retune "
                                 "takes it over 0.5 s; one without ignores it)")
            return
        if self.pad is None or self.pending is None:
            return
        if self.live is None or not self.live.running:
            self.retuned.text = "the run ended before the gains were sent"
            return
        ramp = float(self.ramp.value or 0.5)
        self.pad.send_gains(self.pending, ramp)
        self.retuned.text = f"sent; the run takes them over {ramp:g} s …"

    def attach(self) -> None:
        """The exported sketch's serial telemetry, as ``upright record`` reads it."""
        self.stop()
        try:
            self.live = LiveRun.serial(str(self.serial_port.value),
                                       int(self.baud.value or 115200))
        except UprightError as error:
            self.status.text = str(error)
            self.live = None
            return
        self.track = []
        self.source.text = f"the sketch's telemetry on {self.serial_port.value}"

    def follow(self) -> None:
        self.stop()
        self.live = LiveRun(str(self.path.value))
        self.track = []
        self.source.text = f"following {self.live.follower.path}"

    def stop(self) -> None:
        if self.live is not None:
            self.live.stop()
        if self.pad is not None:
            self.pad.close()
        self.pad = None

    def tick(self) -> None:
        live = self.live
        if live is None:
            return
        try:
            live.poll()
        except UprightError as error:
            self.status.text = str(error)
            self.live = None
            return
        if self.pad is not None and live.running:
            self.pad.send(*self.command)  # the run's dead man's handle wants a stream
        data = live.series()
        if not data:
            return
        self.track.append([float(live.pose[0]), float(live.pose[1])])
        del self.track[:-500]
        degrees: dict[str, list[Any]] = {
            k: [None if v is None else math.degrees(v) for v in data[k]]
            for k in ("x_hat[2]", "x_hat[3]") if k in data}
        self.tilt.options.clear()
        self.tilt.options.update(charts.live_series(
            {"t": data["t"], **degrees}, {"x_hat[2]": "tilt (deg)",
                                          "x_hat[3]": "tilt rate (deg/s)"}, "tilt"))
        self.tilt.update()
        self.duty.options.clear()
        self.duty.options.update(charts.live_series(
            data, {"u_applied[0]": "duty left", "u_applied[1]": "duty right",
                   "r[speed]": "speed command (m/s)", "x_hat[1]": "speed (m/s)",
                   "battery": "battery (V)"}, "duties and speed"))
        self.duty.update()
        self.top.options.clear()
        self.top.options.update(charts.live_pose(self.track, float(live.pose[2])))
        self.top.update()
        innovations = {c: c.removeprefix("innovation[").rstrip("]") for c in data
                       if c.startswith("innovation[")}
        if innovations:  # the estimator's, where the log keeps them (the Kalman filters)
            self.innovations.options.clear()
            self.innovations.options.update(charts.live_series(
                data, innovations, "the estimator's innovations (measured − predicted)"))
            self.innovations.update()
        last = {k: v[-1] for k, v in data.items() if v}
        for event in live.events:
            if event.get("kind") == "gains":
                self.retuned.text = (f"the run took the new gains at t = "
                                     f"{event['time']:.2f} s, over {event['ramp']:g} s")
            elif event.get("kind") == "gains refused":
                self.retuned.text = f"the run refused the gains: {event.get('reason')}"
        ended = live.follower.ended
        self.status.text = (
            f"rows {live.rows} · t {last.get('t') or 0:.1f} s · tilt "
            f"{math.degrees(last.get('x_hat[2]') or 0):+.1f}° · speed "
            f"{last.get('x_hat[1]') or 0:+.2f} m/s · command "
            f"{last.get('r[speed]') or 0:+.2f} m/s "
            f"{last.get('r[yaw_rate]') or 0:+.2f} rad/s"
            + ("" if ended is None else f" · ended: {ended.get('reason', '')}"))
        ui.run_javascript(f"window.uprightRobot.live = {{tilt: {last.get('x_hat[2]') or 0}, "
                          f"height: {self.height}, r: 0.04}}")


class IdentifyPage:
    """The identify view: an experiment's logs dropped on the page, fitted by
    ``upright identify``'s own code (:func:`upright.app.identify.identify_logs`), the fit's
    figure, the parameters with their 95% intervals, and "use these" into the design."""

    def __init__(self, design: DesignPage) -> None:
        self.design = design
        self.folder = Path(tempfile.mkdtemp(prefix="upright-studio-identify-"))
        self.logs: list[Path] = []
        self.placed: dict[int, Path] = {}  # 0: the log (a swing's bare one), 1: the loaded one
        self.updates: dict[str, dict[str, Any]] = {}
        self.result: dict[str, Any] = {}

    def build(self) -> None:
        from upright.app.identify import EXPERIMENTS

        with ui.row().classes("items-end gap-2"):
            self.experiment = ui.select(list(EXPERIMENTS), value="swing",
                                        label="experiment").classes("w-32").props(
                'data-testid="id-experiment"')
            self.bandwidth = ui.number("imu: --bandwidth (Hz)").classes("w-40").props(
                'dense data-testid="id-bandwidth"')
            self.added_mass = ui.number("swing: --added-mass (kg)").classes("w-40").props(
                'dense data-testid="id-added-mass"')
            self.added_distance = ui.number("swing: --added-distance (m)").classes(
                "w-44").props('dense data-testid="id-added-distance"')
            self.latency = ui.number("wheels: --latency (s)", value=0.0).classes(
                "w-40").props('dense data-testid="id-latency"')
        # two places, not one list: uploads end in any order, and a swing's two logs are not
        # interchangeable (the bare one, then the one with the mass)
        with ui.row().classes("gap-2"):
            ui.upload(label="drop the log here (swing: the bare one)", auto_upload=True,
                      on_upload=lambda e: self.uploaded(e, 0)).classes("w-80").props(
                'data-testid="id-upload"')
            ui.upload(label="swing: the loaded one", auto_upload=True,
                      on_upload=lambda e: self.uploaded(e, 1)).classes("w-80").props(
                'data-testid="id-upload-loaded"')
        self.files = ui.label("no log yet").props('data-testid="id-files"')
        with ui.row().classes("gap-2"):
            ui.button("Identify", on_click=self.fit).props('data-testid="id-run"')
            ui.button("Clear the logs", on_click=self.clear).props('flat')
            self.use = ui.button("Use these in the design", on_click=self.take).props(
                'data-testid="id-use"')
            self.use.set_enabled(False)
        self.message = ui.label("").classes("text-sm").props('data-testid="id-message"')
        self.table = ui.table(columns=[
            {"name": n, "label": n, "field": n, "align": "left"}
            for n in ("parameter", "value", "95% interval", "unit", "config key")],
            rows=[]).props('dense flat data-testid="id-table"')
        self.figure = ui.image().classes("w-[56rem]").props('data-testid="id-figure"')

    async def uploaded(self, event: Any, place: int) -> None:
        name = Path(event.file.name).name or "log.csv"
        path = self.folder / str(place) / name  # its own name, in the figure too
        path.parent.mkdir(exist_ok=True)
        await event.file.save(path)
        self.placed[place] = path
        self.logs = [self.placed[i] for i in sorted(self.placed)]
        self.files.text = "logs: " + ", ".join(p.name for p in self.logs)

    def clear(self) -> None:
        import shutil

        for path in self.logs:
            shutil.rmtree(path.parent, ignore_errors=True)
        self.logs = []
        self.placed.clear()
        self.files.text = "no log yet"

    def close(self) -> None:
        import shutil

        shutil.rmtree(self.folder, ignore_errors=True)

    async def fit(self) -> None:
        from upright.app.identify import identify_logs

        if not self.logs:
            self.message.text = "drop a log on the page first"
            return
        config = self.folder / Path(self.design.workspace.source).name
        config.write_text(self.design.workspace.text(), encoding="utf-8")
        plot = self.folder / "fit.png"
        plot.unlink(missing_ok=True)
        experiment = str(self.experiment.value)

        def number(field: Any) -> float | None:
            return None if field.value in (None, "") else float(field.value)

        self.message.text = f"identifying: {experiment} …"
        try:
            result, updates = await run.io_bound(lambda: identify_logs(
                experiment, [str(p) for p in self.logs], config=str(config),
                bandwidth=number(self.bandwidth), added_mass=number(self.added_mass),
                added_distance=number(self.added_distance),
                latency=number(self.latency) or 0.0, plot=str(plot)))
        except UprightError as error:
            self.message.text = str(error)
            self.use.set_enabled(False)
            return
        self.result, self.updates = result, updates
        self.table.rows = parameter_rows(result)
        self.table.update()
        if plot.exists():
            import base64

            self.figure.set_source("data:image/png;base64,"
                                   + base64.b64encode(plot.read_bytes()).decode())
        keys = [f"{t}.{k}" for t, v in updates.items() for k in v]
        warnings = result.get("warnings", [])
        self.message.text = ((f"identified {', '.join(keys)}" if keys else
                              "nothing the config takes")
                             + ("; " + "; ".join(warnings) if warnings else ""))
        self.use.set_enabled(bool(keys))

    async def take(self) -> None:
        shown = " ".join(p.name for p in self.logs)
        try:
            config = self.design.workspace.identified(
                self.updates, self.result, f"identify {self.experiment.value} {shown}")
        except UprightError as error:
            self.message.text = str(error)
            return
        self.design.rebuild_controls()
        view = await run.io_bound(lambda: evaluate(config, "B").as_dict())
        self.design.show(view)
        self.message.text = "the design now uses " + ", ".join(
            f"{t}.{k}" for t, v in self.updates.items() for k in v)


def parameter_rows(result: Any) -> list[dict[str, str]]:
    """The identified parameters with their intervals, wherever the result holds them."""
    rows: list[dict[str, str]] = []

    def walk(node: Any, name: str) -> None:
        if isinstance(node, dict):
            if "ci" in node and "value" in node:
                value, ci = node.get("value"), node.get("ci") or [None, None]
                rows.append({"parameter": name, "value": _fmt(value, 5),
                             "95% interval": f"[{_fmt(ci[0], 4)}, {_fmt(ci[1], 4)}]",
                             "unit": str(node.get("unit") or ""),
                             "config key": str(node.get("config") or "")})
                return
            for key, value in node.items():
                walk(value, f"{name}.{key}" if name else str(key))
        elif isinstance(node, list):
            for i, value in enumerate(node):
                walk(value, f"{name}[{i}]")

    walk({k: v for k, v in result.items() if k in ("parameters", "channels", "wheels",
                                                    "motors")}, "")
    for channel, values in (result.get("channels") or {}).items():
        if isinstance(values, dict) and "density" in values:
            ci = values.get("density_ci") or [None, None]
            rows.append({"parameter": f"{channel} noise density",
                         "value": _fmt(values["density"], 5),
                         "95% interval": f"[{_fmt(ci[0], 4)}, {_fmt(ci[1], 4)}]",
                         "unit": "per √Hz", "config key": ""})
    return rows


def build(open_workspace: Any, token: str | None = None) -> None:
    """Register the page: ``open_workspace()`` gives each tab its config."""
    if token is not None:
        from starlette.middleware.base import BaseHTTPMiddleware
        from starlette.responses import PlainTextResponse

        async def check(request: Any, call_next: Any) -> Any:
            given = request.query_params.get("token") or request.cookies.get("upright-token")
            if given != token:
                return PlainTextResponse("upright studio: this page needs its token "
                                         "(the URL `upright studio` printed)", status_code=403)
            response = await call_next(request)
            response.set_cookie("upright-token", token, httponly=True, samesite="strict")
            return response

        app.add_middleware(BaseHTTPMiddleware, dispatch=check)

    @ui.page("/")
    async def index() -> None:
        ui.add_head_html(ROBOT_JS)
        workspace: Workspace = open_workspace()
        design = DesignPage(workspace)
        live = LivePage(design)
        identify = IdentifyPage(design)
        with ui.header().classes("items-center py-1"):
            ui.label(f"upright studio — {workspace.source}").classes("text-lg")
            # the view's version and numbers, for tests and the benchmark (in the header: there
            # whichever tab is shown)
            design.state = ui.element("div").props('data-testid="state" data-version="0"')
            with ui.tabs() as tabs:
                design_tab = ui.tab("Design").props('data-testid="tab-design"')
                live_tab = ui.tab("Live").props('data-testid="tab-live"')
                identify_tab = ui.tab("Identify").props('data-testid="tab-identify"')
        def shown(event: Any) -> None:
            live.shown = event.value in (live_tab, "Live")

        with ui.tab_panels(tabs, value=design_tab, on_change=shown).classes("w-full"):
            with ui.tab_panel(design_tab), ui.row().classes("w-full no-wrap gap-4"):
                design.controls_box = ui.column().classes("w-96 shrink-0")
                with design.controls_box:
                    design.controls()
                with ui.column().classes("grow"):
                    design.plots()
            with ui.tab_panel(live_tab):
                live.build()
            with ui.tab_panel(identify_tab):
                identify.build()
        ui.context.client.on_disconnect(live.stop)
        ui.context.client.on_disconnect(identify.close)
        design.notice.text = ("computing the design (a machine's first run compiles upright's "
                              "kernels, once: the terminal counts the seconds) …")
        view = await run.io_bound(lambda: evaluate(workspace.config, "B").as_dict())
        design.notice.text = ""
        design.show(view)

