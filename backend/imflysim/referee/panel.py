"""The referee panel (viser GUI): run control, scenario setup, view, node table.

Every action goes through the :class:`~imflysim.runtime.Runtime`'s methods — the same
command path as the REST API — never to nodes. Callbacks run on viser's thread
pool; the Runtime's methods are thread-safe. An action that fails (wrong state, a
scenario the schema refuses) shows its message in the panel and changes nothing.

Sections:
  *Simulation* — state, time, speed, achieved real-time factor; Start, Pause,
  Resume, Restart (back to t = 0 and run); speed (×k, real time, max).
  *Scenario* — pick a file under ``scenarios/`` or edit the running scenario:
  wind, turbulence, start time, per-group model / count / SIL-HIL; Apply validates.
  *View* — camera presets (overview, top-down, follow node, chase node), vehicle
  size, node selection, the selected node's HUD (instruments and table).
  *Timeline* — the moment shown: live, or the recent past (scrub, play, speed); in a
  replay, the whole recording, and its controls drive the replay (``timeline.ReplayTimeline``).
  *Layers* — one checkbox per layer.
  *Scoreboard* — per camp: nodes up and lost, and the swarm work's score.
  *Nodes* — the node status table (``status.py``), a page of ``status.PAGE_ROWS`` rows at a time.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from pathlib import Path
from typing import TYPE_CHECKING

import viser
import yaml

from imflysim.errors import IMFlySimError, ScenarioError
from imflysim.physics.models import available_models
from imflysim.referee import scenario_edit as se
from imflysim.referee import status as st
from imflysim.referee.camera import CameraPreset
from imflysim.referee.focus import Focus
from imflysim.referee.hud import Hud
from imflysim.referee.layers import LayerList
from imflysim.referee.status import StatusTable
from imflysim.referee.timeline import PLAYBACK_SPEEDS, Playback, ReplayTimeline, Timeline
from imflysim.sim.snapshot import Snapshot

if TYPE_CHECKING:
    from imflysim.runtime import Runtime

log = logging.getLogger(__name__)

SPEEDS: dict[str, float | None] = {
    "0.25×": 0.25,
    "0.5×": 0.5,
    "1× (real time)": 1.0,
    "2×": 2.0,
    "5×": 5.0,
    "10×": 10.0,
    "100×": 100.0,
    "max": None,
}
CURRENT = "(running scenario)"
NO_NODE = "—"
VEHICLE_SIZES: dict[str, float | None] = {
    "auto (far ones ≥ 20 px)": None,
    "true size": 1.0,
    "5× true size": 5.0,
    "20× true size": 20.0,
    "50× true size": 50.0,
}
"""Vehicle size choices: a fixed boost over true size, or None for the automatic boost."""
AUTO_SIZE = next(k for k, v in VEHICLE_SIZES.items() if v is None)
TIMELINE_SPEEDS = {f"{k:g}×": k for k in PLAYBACK_SPEEDS}


_tls = threading.local()


def _user(fn):
    """Wrap a GUI callback so it ignores updates the panel itself assigns.

    viser calls ``on_update`` callbacks synchronously on assignment from Python, so
    a thread-local flag set around our own assignments tells them apart.
    """

    def callback(event) -> None:
        if not getattr(_tls, "muted", False):
            fn(event)

    return callback


@contextlib.contextmanager
def _muted():
    previous = getattr(_tls, "muted", False)
    _tls.muted = True
    try:
        yield
    finally:
        _tls.muted = previous


def speed_label(speed: float | None) -> str:
    for label, value in SPEEDS.items():
        if value == speed:
            return label
    return f"{speed:g}×"


class RefereePanel:
    def __init__(
        self,
        server: viser.ViserServer,
        runtime: Runtime,
        layers: LayerList,
        focus: Focus,
        status_table: StatusTable,
        hud: Hud,
        timeline: Timeline | ReplayTimeline,
        set_vehicle_size,
        go_camera,
        frame_stats,
    ):
        self._server = server
        self._runtime = runtime
        self._layers = layers
        self._focus = focus
        self._table = status_table
        self._hud = hud
        self._timeline = timeline
        self._go_camera = go_camera
        self._frame_stats = frame_stats
        self._scenarios_dir = Path(runtime.settings.scenarios_dir)
        self._aircraft_dir = Path(runtime.settings.aircraft_dir)
        self._last = {"status": 0.0, "hud": 0.0, "table": 0.0, "timeline": 0.0, "score": 0.0}
        self.scoreboard = None
        """``(snapshot) -> html`` for the scoreboard (the service sets it)."""
        self._table_html = ""
        self._page = 0
        """The node table's page (``status.page_indices``)."""
        self._page_labels: tuple[str, ...] = ()
        self._node_ids: list[str] = []
        self._base_name = CURRENT
        self._base_data: dict = {}
        self._group_widgets: list[tuple[se.GroupEdit, object, object, object, list]] = []
        gui = server.gui
        # No share button: it would tunnel the referee to a public viser server.
        gui.configure_theme(control_width="large", dark_mode=False, show_share_button=False)

        with gui.add_folder("Simulation", order=0):
            self.status_md = gui.add_markdown("…")
            self.start_button = gui.add_button("Start", color="green", icon=viser.Icon.PLAYER_PLAY)
            self.pause_button = gui.add_button("Pause", icon=viser.Icon.PLAYER_PAUSE)
            self.resume_button = gui.add_button("Resume", icon=viser.Icon.PLAYER_PLAY)
            self.restart_button = gui.add_button(
                "Restart", icon=viser.Icon.REFRESH, hint="Back to t = 0 (same scenario and seed) and run"
            )
            self.speed = gui.add_dropdown("Speed", tuple(SPEEDS), initial_value=speed_label(runtime.runner.speed))
            self.message = gui.add_markdown("")
        self.start_button.on_click(lambda _: self._do("started", runtime.start))
        self.pause_button.on_click(lambda _: self._do("paused", runtime.pause))
        self.resume_button.on_click(lambda _: self._do("resumed", runtime.resume))
        self.restart_button.on_click(lambda _: self._do("restarted", self._restart))
        self.speed.on_update(
            _user(lambda _: self._do(f"speed {self.speed.value}", lambda: runtime.set_speed(SPEEDS[self.speed.value])))
        )

        with gui.add_folder("Scenario", order=1, expand_by_default=False):
            self.file = gui.add_dropdown("Scenario", self._file_options(), initial_value=CURRENT)
            self.wind_speed = gui.add_number("Wind (m/s)", 0.0, min=0.0, max=40.0, step=0.5)
            self.wind_from = gui.add_number("Wind from (°)", 0.0, min=0.0, max=359.0, step=1.0)
            self.turb_type = gui.add_dropdown("Turbulence", se.TURBULENCE_TYPES)
            self.turb_severity = gui.add_dropdown("Severity", se.TURBULENCE_SEVERITIES, initial_value="light")
            self.start_time = gui.add_text("Start time (UTC)", "")
            self.groups_folder = gui.add_folder("Groups")
            self.apply_button = gui.add_button("Apply", color="blue", hint="Validate, load and reset to t = 0")
            self.revert_button = gui.add_button("Revert", hint="Back to the running scenario")
            self.setup_message = gui.add_markdown("")
        self.file.on_update(_user(lambda _: self._pick_file(self.file.value)))
        self.apply_button.on_click(lambda _: self.apply())
        self.revert_button.on_click(lambda _: self._revert())

        with gui.add_folder("View", order=2):
            self.camera = gui.add_button_group("Camera", tuple(p.value for p in CameraPreset))
            self.camera.on_click(lambda _: self._camera(self.camera.value))
            self.vehicle_size = gui.add_dropdown(
                "Vehicle size",
                tuple(VEHICLE_SIZES),
                initial_value=AUTO_SIZE,
                hint="True size is the aircraft's real span; auto enlarges far vehicles so each stays visible",
            )
            self.vehicle_size.on_update(lambda _: set_vehicle_size(VEHICLE_SIZES[self.vehicle_size.value]))
            self.node = gui.add_dropdown("Node", (NO_NODE,), initial_value=NO_NODE)
            self.node.on_update(_user(lambda _: self._select(self.node.value)))
            self.camera_message = gui.add_markdown("")
            self.hud_svg = gui.add_html("")
            self.hud_md = gui.add_markdown(hud.markdown(runtime.runner.latest, None))

        with gui.add_folder("Timeline", order=3):
            self.timeline_md = gui.add_markdown("**LIVE**")
            self.time_slider = gui.add_slider(
                "Time (s)",
                min=0.0,
                max=1.0,
                step=0.1,
                initial_value=0.0,
                hint="Scrub the recent past (the view pauses there)",
            )
            self.time_slider.on_update(_user(lambda _: self._scrub(self.time_slider.value)))
            self.play_button = gui.add_button(
                "Play", icon=viser.Icon.PLAYER_PLAY, hint="Play the recent past from the moment shown"
            )
            self.hold_button = gui.add_button("Hold", icon=viser.Icon.PLAYER_PAUSE, hint="Hold the moment shown")
            self.live_button = gui.add_button(
                "Live", color="red", icon=viser.Icon.BROADCAST, hint="Back to the live run"
            )
            self.timeline_speed = gui.add_dropdown("Playback speed", tuple(TIMELINE_SPEEDS), initial_value="1×")
        if not timeline.live_available:  # a replay: the slider spans the recording; no live end
            self.time_slider.hint = "Scrub the recording (the replay holds there; REST and the stream follow)"
            self.play_button.hint = "Play the recording from the moment shown"
            self.live_button.visible = False
        self.play_button.on_click(lambda _: self._timeline_action(self._timeline.play, "play"))
        self.hold_button.on_click(
            lambda _: self._timeline_action(lambda: self._timeline.pause(self._runtime.runner.latest), "hold")
        )
        self.live_button.on_click(lambda _: self._timeline_action(self._timeline.go_live, "live"))
        self.timeline_speed.on_update(
            _user(
                lambda _: self._timeline_action(
                    lambda: self._timeline.set_speed(TIMELINE_SPEEDS[self.timeline_speed.value]),
                    f"playback speed {self.timeline_speed.value}",
                )
            )
        )

        with gui.add_folder("Layers", order=4, expand_by_default=False):
            self.layer_boxes = {}
            for layer in layers:
                box = gui.add_checkbox(layer.label, layer.visible)
                box.on_update(self._make_layer_toggle(layer.name, box))
                self.layer_boxes[layer.name] = box

        with gui.add_folder("Scoreboard", order=5):
            self.scoreboard_html = gui.add_html("")

        with gui.add_folder("Nodes", order=6):
            self.table_page = gui.add_dropdown(
                "Rows", (st.page_label(0, 0),), hint=f"The table shows {st.PAGE_ROWS} nodes at a time"
            )
            self.table_page.visible = False
            self.table_html = gui.add_html("")
        self.table_page.on_update(_user(lambda _: self._show_page(self.table_page.value)))

        self._revert()

    # -- run control ---------------------------------------------------------------
    def _restart(self) -> None:
        self._runtime.reset()
        self._runtime.start()

    def _do(self, what: str, action) -> bool:
        try:
            action()
        except IMFlySimError as exc:
            self.message.content = f"<span style='color:#c00'>⚠ {exc}</span>"
            return False
        except Exception as exc:  # never let a click kill the panel
            log.exception("referee action %s failed", what)
            self.message.content = f"<span style='color:#c00'>⚠ {type(exc).__name__}: {exc}</span>"
            return False
        self.message.content = f"✓ {what}"
        self.refresh(self._runtime.runner.latest, force=True)
        return True

    # -- scenario setup -----------------------------------------------------------------
    def _file_options(self) -> tuple[str, ...]:
        files = sorted(p.name for p in self._scenarios_dir.glob("*.yaml")) if self._scenarios_dir.is_dir() else []
        return (CURRENT, *files)

    def _pick_file(self, name: str) -> None:
        if name == CURRENT:
            self._revert()
            return
        path = self._scenarios_dir / name
        try:
            data = yaml.safe_load(path.read_text())
            if not isinstance(data, dict):
                raise ValueError("not a mapping")
        except Exception as exc:
            self.setup_message.content = f"<span style='color:#c00'>⚠ {name}: cannot read: {exc}</span>"
            return
        self._set_base(name, data)
        self.setup_message.content = f"Editing **{name}** — Apply to load it."

    def _revert(self) -> None:
        with _muted():
            self.file.options = self._file_options()
            self.file.value = CURRENT
        self._set_base(CURRENT, self._runtime.scenario.model_dump(mode="json"))
        self.setup_message.content = ""

    def _set_base(self, name: str, data: dict) -> None:
        self._base_name, self._base_data = name, data
        self.fill(se.edits_from(data))

    def fill(self, edits: se.ScenarioEdits) -> None:
        """Show ``edits`` in the form (rebuilds the per-group rows)."""
        self.wind_speed.value = edits.wind_speed_mps
        self.wind_from.value = edits.wind_from_deg
        self.turb_type.value = edits.turbulence_type if edits.turbulence_type in se.TURBULENCE_TYPES else "none"
        self.turb_severity.value = (
            edits.turbulence_severity if edits.turbulence_severity in se.TURBULENCE_SEVERITIES else "light"
        )
        self.start_time.value = edits.start_time
        for _, *handles, extra in self._group_widgets:
            for h in [*handles, *extra]:
                h.remove()
        self._group_widgets = []
        models = available_models(self._aircraft_dir)
        gui = self._server.gui
        with self.groups_folder:
            for g in edits.groups:
                title = gui.add_markdown(f"**{g.name}** · camp {g.camp}")
                options = tuple(models if g.model in models else [g.model, *models])
                model = gui.add_dropdown(f"{g.name} model", options, initial_value=g.model)
                count = gui.add_number(f"{g.name} count", g.count, min=1, max=5000, step=1)
                link = gui.add_dropdown(
                    f"{g.name} link",
                    se.LINK_OPTIONS,
                    initial_value=g.link if g.link in se.LINK_OPTIONS else "sil",
                    hint="HIL is unavailable until the HIL bridge exists",
                )
                self._group_widgets.append((g, model, count, link, [title]))

    def edits(self) -> se.ScenarioEdits:
        """What the form shows now."""
        return se.ScenarioEdits(
            wind_speed_mps=float(self.wind_speed.value),
            wind_from_deg=float(self.wind_from.value),
            turbulence_type=self.turb_type.value,
            turbulence_severity=self.turb_severity.value,
            start_time=self.start_time.value,
            groups=[
                se.GroupEdit(g.name, g.camp, model.value, int(count.value), link.value)
                for g, model, count, link, _ in self._group_widgets
            ],
        )

    def apply(self) -> bool:
        """Validate the form and load it (resets to t = 0); on error show it, change nothing."""
        data = se.apply_edits(self._base_data, self.edits())
        signing = self._runtime.scenario.mavlink_signing
        if self._base_name == CURRENT and signing is not None:  # a dump never holds the keys: keep them
            data["mavlink_signing"] = signing.secret_data()
        source = self._base_name if self._base_name != CURRENT else "referee panel"
        running_access = self._runtime.scenario.access
        if self._base_name == CURRENT and running_access is not None:  # a dump never holds the tokens: keep them
            data["access"] = running_access.secret_data()
        try:
            scenario = self._runtime.apply_scenario_data(data, source=source)
        except ScenarioError as exc:
            lines = "<br>".join(f"{p or '(scenario)'}: {m}" for p, m in exc.problems)
            self.setup_message.content = f"<span style='color:#c00'>⚠ not applied — {exc.source}:<br>{lines}</span>"
            return False
        except Exception as exc:
            log.exception("applying a scenario from the referee failed")
            self.setup_message.content = f"<span style='color:#c00'>⚠ not applied: {type(exc).__name__}: {exc}</span>"
            return False
        self._revert()
        self.setup_message.content = f"✓ applied **{scenario.name}** ({scenario.node_count} nodes); press Start"
        self.refresh(self._runtime.runner.latest, force=True)
        return True

    # -- view ---------------------------------------------------------------------------
    def _make_layer_toggle(self, name: str, box):
        return lambda _: self._layers[name].set_visible(box.value)

    def _select(self, value: str) -> None:
        index = self._node_ids.index(value) if value in self._node_ids else None
        self._focus.select(index)
        if index is not None and index // st.PAGE_ROWS < len(self._page_labels):  # the node table shows its row
            self._page = index // st.PAGE_ROWS
            with _muted():
                self.table_page.value = self._page_labels[self._page]
        self.refresh(self._runtime.runner.latest, force=True)

    def _camera(self, value: str) -> None:
        preset = CameraPreset(value)
        if preset.needs_node and self._focus.selected is None:
            self.camera_message.content = f"<span style='color:#c00'>⚠ {value}: select a node first</span>"
            return
        self.camera_message.content = ""
        self._go_camera(preset)

    def _scrub(self, value: float) -> None:
        self._timeline_action(lambda: self._timeline.scrub(float(value)), f"scrub to {float(value):g} s")

    def _timeline_action(self, action, what: str = "timeline") -> None:
        """A timeline control; in a replay it drives the runtime, so a refusal shows in the panel."""
        try:
            action()
        except (IMFlySimError, ValueError) as exc:
            self.message.content = f"<span style='color:#c00'>⚠ {what}: {exc}</span>"
        self._refresh_timeline(force=True)
        if not self._timeline.live_available:
            self._refresh_status()

    def _refresh_timeline(self, force: bool = False) -> None:
        latest = self._runtime.runner.latest
        span = self._timeline.source.span_s()
        state = self._timeline.state
        text = self._timeline.status_text(latest)
        if text != self.timeline_md.content:
            self.timeline_md.content = text
        speed_label = next((k for k, v in TIMELINE_SPEEDS.items() if v == self._timeline.speed), None)
        if speed_label is not None and self.timeline_speed.value != speed_label:
            with _muted():  # a replay's speed is the runner's: set from REST or the Simulation folder too
                self.timeline_speed.value = speed_label
        if span is None:
            return
        lo, hi = float(span[0]), max(float(span[1]), float(span[0]) + 0.1)
        shown = self._timeline.shown_time_s(latest)
        with _muted():
            if self.time_slider.min != lo:
                self.time_slider.min = lo
            if self.time_slider.max != hi:
                self.time_slider.max = hi
            value = round(min(max(shown, lo), hi), 1)
            if abs(self.time_slider.value - value) >= 0.05 and (force or state is not Playback.PAUSED):
                self.time_slider.value = value

    def on_rebuild(self, snapshot: Snapshot) -> None:
        """A new node set: node list, selection, labels default, the form."""
        self._node_ids = [info.node_id for info in snapshot.nodes]
        selected = self._focus.selected
        with _muted():
            self.node.options = (NO_NODE, *self._node_ids)
            self.node.value = self._node_ids[selected] if selected is not None else NO_NODE
        self._page_labels = tuple(
            st.page_label(k, len(self._node_ids)) for k in range(st.page_count(len(self._node_ids)))
        )
        self._page = 0
        with _muted():
            self.table_page.options = self._page_labels
            self.table_page.value = self._page_labels[0]
            self.table_page.visible = len(self._node_ids) > st.PAGE_ROWS
        if self._base_name == CURRENT:
            self._revert()

    def _show_page(self, label: str) -> None:
        if label in self._page_labels:
            self._page = self._page_labels.index(label)
            self.refresh(self._runtime.runner.latest, force=True)

    # -- periodic refresh (from the referee thread) -------------------------------------
    def refresh(self, snapshot: Snapshot, force: bool = False) -> None:
        now = time.monotonic()
        if force or now - self._last["status"] >= 0.25:
            self._last["status"] = now
            self._refresh_status()
        if force or now - self._last["hud"] >= 0.2:
            self._last["hud"] = now
            self.hud_md.content = self._hud.markdown(snapshot, self._focus.selected)
            svg = self._hud.instruments_svg(snapshot, self._focus.selected)
            if svg != self.hud_svg.content:
                self.hud_svg.content = svg
        if force or now - self._last["timeline"] >= 0.25:
            self._last["timeline"] = now
            self._refresh_timeline()
        if self.scoreboard is not None and (force or now - self._last["score"] >= 1.0):
            self._last["score"] = now
            board = self.scoreboard(snapshot)
            if board != self.scoreboard_html.content:
                self.scoreboard_html.content = board
        if force or now - self._last["table"] >= 1.0:
            self._last["table"] = now
            colors = {c.name: c.color for c in self._runtime.scenario.camps}
            table = self._table.html(snapshot, colors, st.page_indices(self._page, len(snapshot.nodes)))
            if table != self._table_html:
                self._table_html = table
                self.table_html.content = table

    def _refresh_status(self) -> None:
        s = self._runtime.status()
        state = s["state"]
        rtf = s["achieved_rtf"]
        stats = self._frame_stats()
        lines = [
            f"**{state.upper()}** · {s['scenario']} · t = {s['time_s']:.1f} s",
            f"speed {speed_label(s['speed'])} · achieved {rtf:.2f}× · "
            f"{s['node_count']} nodes, {s['crashed_count']} crashed",
        ]
        if stats:
            lines.append(f"referee frame {stats:.2f} ms")
        if s.get("error"):
            lines.append(f"<span style='color:#c00'>⚠ {s['error']}</span>")
        content = "  \n".join(lines)
        if content != self.status_md.content:
            self.status_md.content = content
        self.start_button.disabled = state != "ready"
        self.pause_button.disabled = state != "running"
        self.resume_button.disabled = state != "paused"
        label = speed_label(s["speed"])
        if label in SPEEDS and self.speed.value != label:
            with _muted():
                self.speed.value = label
