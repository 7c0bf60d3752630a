"""The Vehicles tab's Signing folder: a passphrase whose SHA-256 is the MAVLink 2 key (as MAVProxy makes it),
sign with it, give it to the selected vehicle (SETUP_SIGNING) or turn the vehicle's signing off (the
all-zero key, signed with the current one). The vehicle answers with a STATUSTEXT, shown here; it takes
SETUP_SIGNING only from its own machine, since the key travels in clear."""

import hashlib

import viser


def key_of(passphrase: str) -> bytes:
    """SHA-256 of the passphrase: MAVProxy's `signing setup PASSPHRASE` key."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


class SigningPanel:
    def __init__(self, gui: viser.GuiApi, app):
        self.app = app
        with gui.add_folder("Signing", expand_by_default=False):
            self.passphrase = gui.add_text("Passphrase", initial_value="", hint="the key is its SHA-256")
            self.sign_button = gui.add_button("Sign with this key")
            self.sign_button.on_click(lambda _: self.sign())
            self.setup_button = gui.add_button("Give the key to the selected vehicle")
            self.setup_button.on_click(lambda _: self.set_up())
            self.off_button = gui.add_button("Turn the selected vehicle's signing off")
            self.off_button.on_click(lambda _: self.turn_off())
            self.status = gui.add_markdown("")

    def _key(self) -> bytes | None:
        text = self.passphrase.value.strip()
        if not text:
            self.status.content = "enter a passphrase first"
            return None
        return key_of(text)

    def sign(self) -> None:
        key = self._key()
        if key is not None:
            with self.app.lock:
                self.app.link.use_signing_key(key)
            self.refresh()

    def set_up(self) -> None:
        key, v = self._key(), self.app.selected_vehicle()
        if key is None or v is None:
            return
        with self.app.lock:
            self.app.link.setup_signing(v.state.system_id, key)
        self.refresh()

    def turn_off(self) -> None:
        v = self.app.selected_vehicle()
        if v is not None:
            with self.app.lock:
                self.app.link.setup_signing(v.state.system_id, None)
            self.refresh()

    def refresh(self) -> None:
        signs = self.app.link.mav.signing.sign_outgoing
        lines = [f"this station {'signs' if signs else 'does not sign'}"]
        v = self.app.selected_vehicle()
        if v is not None:
            said = [line.text for line in v.state.statustext if "signing" in line.text or "refused" in line.text]
            if said:
                lines.append(f"vehicle {v.state.system_id}: {said[-1]}")
        self.status.content = "  \n".join(lines)
