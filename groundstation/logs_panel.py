"""The Logs tab: the selected vehicle's on-board flight logs over MAVLink (LOG_REQUEST_LIST, then
LOG_REQUEST_DATA / LOG_DATA with a progress bar), saved under the ground station's data directory and
offered to the browser; erase (not while armed); and the telemetry log being recorded."""

import time
from datetime import datetime, timezone
from pathlib import Path

import viser

from groundstation.log_client import LogEntry


def entry_label(e: LogEntry) -> str:
    when = datetime.fromtimestamp(e.time_utc, timezone.utc).strftime("%Y-%m-%d %H:%M:%S") if e.time_utc else "?"
    return f"{e.id}: {when} UTC, {e.size / 1024:.1f} KiB"


class LogsPanel:
    def __init__(self, gui: viser.GuiApi, app, download_dir: Path, recorder=None):
        self.app, self.download_dir, self.recorder = app, Path(download_dir), recorder
        self.entries: list[LogEntry] = []
        self.last_file: Path | None = None
        self.refresh_button = gui.add_button("List the vehicle's logs")
        self.refresh_button.on_click(lambda _: self.list())
        self.select = gui.add_dropdown("Log", options=["none"], initial_value="none")
        self.download_button = gui.add_button("Download")
        self.download_button.on_click(lambda _: self.download())
        self.cancel_button = gui.add_button("Cancel")
        self.cancel_button.on_click(lambda _: self._cancel())
        self.progress = gui.add_progress_bar(0.0)
        self.status = gui.add_markdown("")
        self.save_button = gui.add_button("Save the downloaded log to this computer", disabled=True)
        self.save_button.on_click(self._save)
        self.erase_button = gui.add_button("Erase all logs on the vehicle", color="red")
        self.erase_button.on_click(lambda _: self._erase())
        self.telemetry_md = gui.add_markdown("")

    def list(self) -> None:
        v = self.app.selected_vehicle()
        if v is None:
            self.status.content = "select a vehicle first"
            return

        def done(ok: bool, text: str, entries: list[LogEntry]) -> None:
            self.entries = entries
            labels = [entry_label(e) for e in entries] or ["none"]
            self.select.options = labels
            self.select.value = labels[-1]
            self.status.content = f"{len(entries)} logs on vehicle {v.state.system_id}" if ok else f"**list**: {text}"
        with self.app.lock:
            v.logs.list(self.app.clock(), done)

    def download(self) -> None:
        v = self.app.selected_vehicle()
        entry = next((e for e in self.entries if entry_label(e) == self.select.value), None)
        if v is None or entry is None:
            self.status.content = "list the logs and choose one first"
            return
        sid = v.state.system_id
        path = self.download_dir / f"vehicle-{sid}" / f"log-{entry.id}-{datetime.now(timezone.utc):%Y%m%dT%H%M%SZ}.mcap"
        path.parent.mkdir(parents=True, exist_ok=True)
        dest = open(path, "wb")
        started = time.monotonic()

        def done(ok: bool, text: str) -> None:
            dest.close()
            seconds = time.monotonic() - started
            if ok:
                self.last_file = path
                self.save_button.disabled = False
                self.status.content = (f"**downloaded** log {entry.id}: {entry.size / 1024:.1f} KiB in {seconds:.1f} s "
                                       f"({entry.size / 1024 / max(seconds, 1e-3):.0f} KiB/s), saved as `{path}`")
            else:
                path.unlink(missing_ok=True)
                self.status.content = f"**download failed**: {text}"
        with self.app.lock:
            v.logs.download(entry.id, entry.size, self.app.clock(), done, dest)
        self.status.content = f"downloading log {entry.id} ({entry.size / 1024:.1f} KiB)"

    def _cancel(self) -> None:
        v = self.app.selected_vehicle()
        if v is not None:
            with self.app.lock:
                v.logs.cancel()

    def _save(self, event) -> None:
        if self.last_file is not None and event.client is not None:
            event.client.send_file_download(self.last_file.name, self.last_file.read_bytes())

    def _erase(self) -> None:
        v = self.app.selected_vehicle()
        if v is None:
            return
        if v.state.armed:
            self.status.content = "**erase refused**: the vehicle is armed (its flight is being logged)"
            return
        with self.app.lock:
            v.logs.erase()
        self.entries = []
        self.select.options = ["none"]
        self.status.content = "erase sent; list again to see"

    def refresh(self) -> None:
        v = self.app.selected_vehicle()
        if v is not None:
            self.progress.value = 100.0 * v.logs.progress
        if self.recorder is not None:
            size = self.recorder.path.stat().st_size if self.recorder.path.exists() else 0
            self.telemetry_md.content = (f"telemetry log `{self.recorder.path}`: {self.recorder.count} messages, "
                                         f"{size / 1e6:.1f} MB on disk")
