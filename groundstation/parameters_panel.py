"""The Parameters tab: download all with progress, grouped by prefix, search, each with its unit, range,
default and description (the registry's metadata, passed in as data); edits validated by the input's
range, sent with PARAM_SET and shown confirmed only on the vehicle's echo; changed-from-default marks;
save to and load from a parameter file; compare a file with the vehicle or with a second file."""

import math
from collections import defaultdict

import viser

from groundstation import param_file

GROUP_HELP = "Parameters are grouped by prefix; * marks a value changed from its default."


class ParametersPanel:
    def __init__(self, gui: viser.GuiApi, app, metadata: dict[str, dict]):
        self.app, self.metadata = app, metadata
        self.inputs: dict[str, viser.GuiInputHandle] = {}
        self.file_a: tuple[str, dict[str, float]] | None = None  # (file name, values)
        self.file_b: tuple[str, dict[str, float]] | None = None
        self._to_apply: list[tuple[str, float]] = []  # (name, value) where file A differs from the vehicle
        self._shown: dict[str, float] = {}  # the vehicle's value last written into each input
        self.download_button = gui.add_button("Download all")
        self.download_button.on_click(lambda _: self._download())
        self.progress = gui.add_progress_bar(0.0)
        self.search = gui.add_text("Search", initial_value="")
        self.search.on_update(lambda _: self._filter())
        self.status = gui.add_markdown("")
        with gui.add_folder("Parameter files", expand_by_default=False):
            self.save_button = gui.add_button("Save vehicle's parameters to a file")
            self.save_button.on_click(self._save)
            self.upload_a = gui.add_upload_button("Load file A", mime_type="*/*")
            self.upload_a.on_upload(lambda _: self._loaded("a"))
            self.upload_b = gui.add_upload_button("Load file B (to compare with A)", mime_type="*/*")
            self.upload_b.on_upload(lambda _: self._loaded("b"))
            self.apply_button = gui.add_button("Write file A's values to the vehicle", disabled=True)
            self.apply_button.on_click(lambda _: self._apply_file())
            self.compare_md = gui.add_markdown("")
        gui.add_markdown(GROUP_HELP)
        groups = defaultdict(list)
        for name in metadata:
            groups[name.split("_")[0]].append(name)
        for group, names in groups.items():
            with gui.add_folder(group, expand_by_default=False):
                for name in names:
                    m = metadata[name]
                    hint = (f"{m['description']} [{m['unit'] or '-'}], range {m['min']:g}..{m['max']:g}, "
                            f"default {m['default']:g}")
                    handle = gui.add_number(name, initial_value=float(m["default"]), min=float(m["min"]),
                                            max=float(m["max"]), step=1 if m["type"] == "int" else None,
                                            hint=hint, disabled=True)
                    handle.on_update(lambda event, n=name: self._edited(n, event))
                    self.inputs[name] = handle

    # ----- vehicle -----
    def _download(self) -> None:
        v = self.app.selected_vehicle()
        if v is not None:
            with self.app.lock:
                v.params.download(self.app.clock())

    def vehicle_values(self) -> dict[str, float]:
        v = self.app.selected_vehicle()
        return {} if v is None else {name: p.value for name, p in v.params.values.items()}

    def refresh(self) -> None:
        """Inputs follow the vehicle's values. An input is written only when the vehicle's value changed
        since it was last written: viser stores a person's edit in the input before our on_update runs,
        and writing the old value back in between would undo the edit. (Each write is also a message.)"""
        v = self.app.selected_vehicle()
        self.progress.value = 100.0 * v.params.progress if v is not None else 0.0
        for name, handle in self.inputs.items():
            value = v.params.values.get(name) if v is not None else None
            if handle.disabled != (value is None):
                handle.disabled = value is None
            if value is not None and name not in v.params.pending:
                m = self.metadata[name]
                if self._shown.get(name) != value.value:
                    self._shown[name] = value.value
                    handle.value = value.value
                changed = not math.isclose(value.value, float(m["default"]), rel_tol=1e-6, abs_tol=1e-12)
                label = f"{name} *" if changed else name
                if handle.label != label:
                    handle.label = label

    def _filter(self) -> None:
        text = self.search.value.strip().upper()
        for name, handle in self.inputs.items():
            handle.visible = not text or text in name or text in self.metadata[name]["description"].upper()

    def _edited(self, name: str, event) -> None:
        if event.client is None:
            return  # our own refresh, not a person's edit
        self.set(name, float(self.inputs[name].value))

    def set(self, name: str, value: float) -> None:
        """PARAM_SET one parameter, reporting the vehicle's confirmation (its echo) or refusal."""
        v = self.app.selected_vehicle()
        if v is None:
            return
        known = v.params.values.get(name)
        if known is not None and math.isclose(known.value, value, rel_tol=1e-7, abs_tol=1e-12):
            return
        m = self.metadata.get(name)
        if m is not None and not (m["min"] <= value <= m["max"]):
            self.status.content = f"{name} = {value:g}: **not sent**, outside {m['min']:g}..{m['max']:g}"
            return
        sent = self.app.clock()
        self.status.content = f"{name} = {value:g}: sent"

        def done(confirmed: bool, reason: str) -> None:
            ms = (self.app.clock() - sent) * 1000
            if confirmed:
                self.status.content = f"{name} = {value:g}: **confirmed** by the vehicle in {ms:.0f} ms"
            else:
                self.status.content = f"{name} = {value:g}: **refused** ({reason})"
                self._shown.pop(name, None)  # the input shows the refused value: write the vehicle's back
            self.refresh()
        with self.app.lock:
            v.params.set(name, value, sent, done)

    # ----- files -----
    def _save(self, event) -> None:
        v = self.app.selected_vehicle()
        if v is None or event.client is None or not v.params.values:
            self.compare_md.content = "download the vehicle's parameters first"
            return
        values = {name: (p.value, p.param_type) for name, p in v.params.values.items()}
        text = param_file.format_qgc(values, v.state.system_id)
        event.client.send_file_download(f"vehicle-{v.state.system_id}.params", text.encode(), save_immediately=True)
        self.compare_md.content = f"saved {len(values)} parameters as vehicle-{v.state.system_id}.params"

    def _loaded(self, which: str) -> None:
        upload = self.upload_a if which == "a" else self.upload_b
        try:
            values = param_file.parse(upload.value.content.decode("utf-8", "replace"))
        except ValueError as e:
            self.compare_md.content = f"**{upload.value.name}**: {e}"
            return
        if which == "a":
            self.file_a = (upload.value.name, values)
        else:
            self.file_b = (upload.value.name, values)
        self.show_comparison()

    def show_comparison(self) -> None:
        """File A against the vehicle (only names both know), and against file B when loaded."""
        if self.file_a is None:
            self.compare_md.content = "load file A first" if self.file_b else ""
            return
        name_a, a = self.file_a
        vehicle = self.vehicle_values()
        parts = []
        if vehicle:
            known = {k: val for k, val in a.items() if k in vehicle}
            unknown = sorted(set(a) - set(vehicle))
            diffs = param_file.compare(known, {k: vehicle[k] for k in known})
            self._to_apply = [(d.name, d.a) for d in diffs]
            parts.append(f"**{name_a} against the vehicle**\n\n"
                         + param_file.compare_markdown(diffs, name_a, "vehicle"))
            if unknown:
                parts.append("not on the vehicle: " + ", ".join(unknown))
        else:
            self._to_apply = []
            parts.append("download the vehicle's parameters to compare with it")
        self.apply_button.disabled = not self._to_apply
        self.apply_button.label = f"Write file A's values to the vehicle ({len(self._to_apply)})"
        if self.file_b is not None:
            name_b, b = self.file_b
            parts.append(f"**{name_a} against {name_b}**\n\n"
                         + param_file.compare_markdown(param_file.compare(a, b), name_a, name_b))
        self.compare_md.content = "\n\n".join(parts)

    def _apply_file(self) -> None:
        for name, value in self._to_apply:
            self.set(name, value)
        self.status.content = f"sent {len(self._to_apply)} values from file A"
