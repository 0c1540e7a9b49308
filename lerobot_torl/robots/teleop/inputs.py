"""Discrete human inputs (takeover toggle, episode events, stage keys) from interchangeable sources.

Every source turns its device into ``KeyEvent(key, pressed)`` and is polled; ``QueueInput`` lets code
and tests inject events. Lerobot-free.
"""

from __future__ import annotations

import logging
import os
import queue
import struct
import threading
from dataclasses import dataclass
from typing import Protocol

logger = logging.getLogger(__name__)


@dataclass(frozen=True)
class KeyEvent:
    key: str  # "space", "s", "1", "pedal", "sense_button", ...
    pressed: bool  # False = released (sources without release events only send presses)


class InputSource(Protocol):
    has_release_events: bool

    def start(self) -> None: ...

    def stop(self) -> None: ...

    def poll(self) -> list[KeyEvent]: ...


class QueueInput:
    """Events pushed from code: tests, GUIs, or a script bridging another device."""

    has_release_events = True

    def __init__(self) -> None:
        self._queue: queue.SimpleQueue[KeyEvent] = queue.SimpleQueue()

    def start(self) -> None:
        pass

    def stop(self) -> None:
        pass

    def press(self, key: str) -> None:
        self._queue.put(KeyEvent(key, True))

    def release(self, key: str) -> None:
        self._queue.put(KeyEvent(key, False))

    def tap(self, key: str) -> None:
        self.press(key)
        self.release(key)

    def poll(self) -> list[KeyEvent]:
        events = []
        while True:
            try:
                events.append(self._queue.get_nowait())
            except queue.Empty:
                return events


def _pynput_name(key) -> str:
    char = getattr(key, "char", None)
    if char:
        return char.lower()
    return str(getattr(key, "name", key)).lower()


class PynputKeyboardInput(QueueInput):
    """Global keyboard listener (X11 / macOS / Windows) with press and release events."""

    def __init__(self) -> None:
        super().__init__()
        self._listener = None

    def start(self) -> None:
        try:
            from pynput import keyboard
        except Exception as exc:  # noqa: BLE001 - ImportError, or no display on a headless box
            raise RuntimeError(
                f"keyboard takeover input needs pynput and a display ({exc}); `pip install pynput`, or use "
                "--teleop.takeover_input=terminal (press-only) or pedal"
            ) from exc
        self._listener = keyboard.Listener(
            on_press=lambda k: self.press(_pynput_name(k)), on_release=lambda k: self.release(_pynput_name(k))
        )
        self._listener.start()

    def stop(self) -> None:
        if self._listener is not None:
            self._listener.stop()
            self._listener = None


class TerminalKeyboardInput(QueueInput):
    """Keys typed into the controlling terminal (works over SSH/Wayland); presses only, so toggle mode."""

    has_release_events = False
    _NAMES = {" ": "space", "\x1b": "esc", "\r": "enter", "\n": "enter"}

    def __init__(self, tty_path: str = "/dev/tty") -> None:
        super().__init__()
        self.tty_path = tty_path
        self._fd: int | None = None
        self._saved = None
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    def start(self) -> None:
        import termios
        import tty

        try:
            self._fd = os.open(self.tty_path, os.O_RDONLY | os.O_NONBLOCK)
        except OSError as exc:
            raise RuntimeError(
                f"terminal takeover input cannot open {self.tty_path} ({exc}); run from a terminal"
            ) from exc
        if os.isatty(self._fd):
            self._saved = termios.tcgetattr(self._fd)
            tty.setcbreak(self._fd)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, daemon=True, name="terminal-keys")
        self._thread.start()

    def _run(self) -> None:
        import select

        while not self._stop.is_set():
            ready, _, _ = select.select([self._fd], [], [], 0.05)
            if not ready:
                continue
            try:
                data = os.read(self._fd, 32).decode(errors="ignore")
            except OSError:
                return
            for ch in data:
                self._queue.put(KeyEvent(self._NAMES.get(ch, ch.lower()), True))

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        if self._fd is not None:
            if self._saved is not None:
                import termios

                termios.tcsetattr(self._fd, termios.TCSADRAIN, self._saved)
            os.close(self._fd)
            self._fd = None


# Linux input_event: struct timeval (two longs), __u16 type, __u16 code, __s32 value.
_EVENT = struct.Struct("llHHi")
EV_KEY = 0x01


def pack_input_event(code: int, value: int, sec: int = 0, usec: int = 0) -> bytes:
    """One EV_KEY input_event as the kernel writes it (value 1 press, 0 release, 2 autorepeat)."""
    return _EVENT.pack(sec, usec, EV_KEY, code, value)


class EvdevPedalInput:
    """A USB foot pedal read from its evdev node (``/dev/input/by-id/...-event-kbd``), press and release.

    Pedals enumerate as keyboards; every key code (or only ``key_code``) becomes the key ``"pedal"``.
    Reads the raw ``input_event`` stream, so no python-evdev is needed.
    """

    has_release_events = True

    def __init__(self, device: str, key_code: int | None = None, key_name: str = "pedal") -> None:
        self.device = device
        self.key_code = key_code
        self.key_name = key_name
        self._fd: int | None = None
        self._pending = b""

    def start(self) -> None:
        try:
            self._fd = os.open(self.device, os.O_RDONLY | os.O_NONBLOCK)
        except OSError as exc:
            raise RuntimeError(
                f"foot pedal: cannot open {self.device} ({exc}); check `ls -l /dev/input/by-id/` for the pedal's "
                "'-event-kbd' node and that your user is in the 'input' group"
            ) from exc

    def stop(self) -> None:
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None

    def poll(self) -> list[KeyEvent]:
        if self._fd is None:
            return []
        try:
            self._pending += os.read(self._fd, _EVENT.size * 64)
        except BlockingIOError:
            pass
        except OSError as exc:
            raise RuntimeError(
                f"foot pedal {self.device} stopped delivering events ({exc}); check the USB cable"
            ) from exc
        events = []
        n = len(self._pending) // _EVENT.size
        for i in range(n):
            _sec, _usec, ev_type, code, value = _EVENT.unpack_from(self._pending, i * _EVENT.size)
            if ev_type == EV_KEY and value in (0, 1) and (self.key_code is None or code == self.key_code):
                events.append(KeyEvent(self.key_name, value == 1))
        self._pending = self._pending[n * _EVENT.size :]
        return events


def make_input(kind: str, *, pedal_device: str = "", pedal_key_code: int | None = None) -> InputSource:
    if kind == "keyboard":
        return PynputKeyboardInput()
    if kind == "terminal":
        return TerminalKeyboardInput()
    if kind == "pedal":
        if not pedal_device:
            raise ValueError(
                "takeover_input=pedal needs --teleop.pedal_device=/dev/input/by-id/<pedal>-event-kbd"
            )
        return EvdevPedalInput(pedal_device, pedal_key_code)
    if kind == "none":
        return QueueInput()
    raise ValueError(f"unknown input '{kind}'; expected keyboard, terminal, pedal or none")
