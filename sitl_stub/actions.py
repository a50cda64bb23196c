"""What a vehicle asks of the server: messages to send, stream changes, a signing key.

The vehicle's state machines never touch a socket or a clock. They return these actions,
and the server encodes, schedules or installs them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

STATUSTEXT_LEN = 50  # STATUSTEXT.text is char[50]


@dataclass(frozen=True)
class Out:
    """A message to send: pymavlink message name and fields."""

    name: str
    fields: dict[str, Any]


@dataclass(frozen=True)
class SetInterval:
    """Change a telemetry stream: interval in seconds, 0 = off, None = default."""

    msgid: int
    interval: float | None


@dataclass(frozen=True)
class SendNow:
    """Send one message now (MAV_CMD_REQUEST_MESSAGE)."""

    msgid: int


@dataclass(frozen=True)
class SetSigning:
    """Install (or, with an all-zero key, remove) the MAVLink 2 signing key."""

    key: bytes
    initial_timestamp: int


Action = Out | SetInterval | SendNow | SetSigning


def status_text(severity: int, text: str) -> Out:
    """A STATUSTEXT (MAV_SEVERITY_*); the server sends a longer text in chunks."""
    return Out("STATUSTEXT", {"severity": severity, "text": text})


def text_chunks(fields: dict[str, Any], text_id: int) -> list[dict[str, Any]]:
    """A STATUSTEXT's fields as PX4 sends them (``streams/STATUSTEXT.hpp``): the text in
    chunks of the field's 50 characters, each with the message's ``id`` and its
    ``chunk_seq``; a text of exactly 50 needs no terminating chunk."""
    text = fields["text"]
    pieces = [text[i : i + STATUSTEXT_LEN] for i in range(0, len(text), STATUSTEXT_LEN)]
    return [
        {**fields, "text": piece, "id": text_id, "chunk_seq": seq}
        for seq, piece in enumerate(pieces or [""])
    ]


def command_ack(command: int, result: int, requester: tuple[int, int]) -> Out:
    """The COMMAND_ACK (MAV_RESULT_*) for ``command``, addressed to (system, component)."""
    return Out(
        "COMMAND_ACK",
        {
            "command": command,
            "result": result,
            "progress": 0,
            "result_param2": 0,
            "target_system": requester[0],
            "target_component": requester[1],
        },
    )
