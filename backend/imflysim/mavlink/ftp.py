"""MAVLink FTP (FILE_TRANSFER_PROTOCOL): a prompt answer from a vehicle with no files to offer.

A simulated node has no file system a ground station could use (no logs, no SD card, no
component metadata files), and its AUTOPILOT_VERSION does not claim
MAV_PROTOCOL_CAPABILITY_FTP. Clients still ask: MAVProxy fetches ``@PARAM/param.pck``
before it falls back to PARAM_REQUEST_LIST, QGroundControl and MAVSDK download what a
COMPONENT_METADATA URI names, scripts list ``/``. Silence would make each of them wait for
its timeout, so every request is answered at once, as PX4's server (``mavlink_ftp.cpp``)
answers for an empty, read-only file system:

- the reply is the request's payload with ``seq_number`` + 1, ``req_opcode`` = the
  request's opcode, ``opcode`` ACK (128) or NAK (129), and for a NAK ``size`` 1 and
  ``data[0]`` the error (PX4 maps ``ENOENT`` to ``kErrFileNotFound``); session and offset
  as sent, the rest of ``data`` zeroed (as PX4 does since it trims replies). It goes to the
  sender's system and component;
- ``ListDirectory`` of the root (``""``, ``"/"``, ``"."``) is an empty directory: NAK
  ``kErrEOF``, which clients read as the end of the listing; of any other path NAK
  ``kErrFileNotFound`` (PX4: ``opendir`` fails);
- ``OpenFileRO``, ``RemoveFile``, ``RemoveDirectory``, ``TruncateFile``, ``Rename``,
  ``CalcFileCRC32``: NAK ``kErrFileNotFound`` (nothing exists);
- ``CreateFile``, ``OpenFileWO``, ``CreateDirectory``: NAK ``kErrFailFileProtected``
  (nothing may be written);
- ``ReadFile``, ``BurstReadFile``, ``WriteFile``, ``TerminateSession``: NAK
  ``kErrInvalidSession`` (no session is ever open);
- ``None`` and ``ResetSessions``: ACK; an unknown opcode NAK ``kErrUnknownCommand``; a
  ``size`` above 239 NAK ``kErrInvalidDataSize``; an ACK or NAK (another server's reply)
  gets no answer.

A request that is sent again (its answer was lost) gets the same answer: nothing here has
state.
"""

from __future__ import annotations

import enum
import struct

from pymavlink.dialects.v20 import common as mav

PAYLOAD_BYTES = 251
HEADER = struct.Struct("<HBBBBBBI")
"""seq_number, session, opcode, size, req_opcode, burst_complete, padding, offset."""
MAX_DATA_BYTES = PAYLOAD_BYTES - HEADER.size  # 239


class Opcode(enum.IntEnum):
    NONE = 0
    TERMINATE_SESSION = 1
    RESET_SESSIONS = 2
    LIST_DIRECTORY = 3
    OPEN_FILE_RO = 4
    READ_FILE = 5
    CREATE_FILE = 6
    WRITE_FILE = 7
    REMOVE_FILE = 8
    CREATE_DIRECTORY = 9
    REMOVE_DIRECTORY = 10
    OPEN_FILE_WO = 11
    TRUNCATE_FILE = 12
    RENAME = 13
    CALC_FILE_CRC32 = 14
    BURST_READ_FILE = 15
    ACK = 128
    NAK = 129


class FtpError(enum.IntEnum):
    """``data[0]`` of a NAK."""

    NONE = 0
    FAIL = 1
    FAIL_ERRNO = 2
    INVALID_DATA_SIZE = 3
    INVALID_SESSION = 4
    NO_SESSIONS_AVAILABLE = 5
    EOF = 6
    UNKNOWN_COMMAND = 7
    FILE_EXISTS = 8
    FILE_PROTECTED = 9
    FILE_NOT_FOUND = 10


ROOT_PATHS = frozenset({"", "/", ".", "./"})
ANSWERS: dict[Opcode, FtpError] = {
    Opcode.NONE: FtpError.NONE,
    Opcode.RESET_SESSIONS: FtpError.NONE,
    Opcode.TERMINATE_SESSION: FtpError.INVALID_SESSION,
    Opcode.READ_FILE: FtpError.INVALID_SESSION,
    Opcode.BURST_READ_FILE: FtpError.INVALID_SESSION,
    Opcode.WRITE_FILE: FtpError.INVALID_SESSION,
    Opcode.LIST_DIRECTORY: FtpError.FILE_NOT_FOUND,  # the root: EOF (answer())
    Opcode.OPEN_FILE_RO: FtpError.FILE_NOT_FOUND,
    Opcode.REMOVE_FILE: FtpError.FILE_NOT_FOUND,
    Opcode.REMOVE_DIRECTORY: FtpError.FILE_NOT_FOUND,
    Opcode.TRUNCATE_FILE: FtpError.FILE_NOT_FOUND,
    Opcode.RENAME: FtpError.FILE_NOT_FOUND,
    Opcode.CALC_FILE_CRC32: FtpError.FILE_NOT_FOUND,
    Opcode.CREATE_FILE: FtpError.FILE_PROTECTED,
    Opcode.OPEN_FILE_WO: FtpError.FILE_PROTECTED,
    Opcode.CREATE_DIRECTORY: FtpError.FILE_PROTECTED,
}
"""What each request gets from a file system that is empty and read-only (module docstring)."""


def answer(request: bytes) -> bytes | None:
    """The reply payload (251 bytes) to a request payload; ``None`` for a reply (ACK/NAK)."""
    request = bytes(request).ljust(PAYLOAD_BYTES, b"\0")[:PAYLOAD_BYTES]
    seq, session, opcode, size, _req, _burst, _pad, offset = HEADER.unpack_from(request)
    if opcode in (Opcode.ACK, Opcode.NAK):
        return None
    if size > MAX_DATA_BYTES:
        error = FtpError.INVALID_DATA_SIZE
    else:
        try:
            error = ANSWERS.get(Opcode(opcode), FtpError.UNKNOWN_COMMAND)
        except ValueError:
            error = FtpError.UNKNOWN_COMMAND
        if opcode == Opcode.LIST_DIRECTORY and _path(request, size) in ROOT_PATHS:
            error = FtpError.EOF  # an empty directory: the listing ends at once
    if error is FtpError.NONE:
        head = HEADER.pack((seq + 1) & 0xFFFF, session, Opcode.ACK, 0, opcode, 0, 0, offset)
        return head.ljust(PAYLOAD_BYTES, b"\0")
    head = HEADER.pack((seq + 1) & 0xFFFF, session, Opcode.NAK, 1, opcode, 0, 0, offset)
    return (head + bytes((error,))).ljust(PAYLOAD_BYTES, b"\0")


def _path(request: bytes, size: int) -> str:
    data = request[HEADER.size : HEADER.size + size]
    return data.split(b"\0", 1)[0].decode("utf-8", "replace")


def on_file_transfer(ep, link, msg) -> None:
    reply = answer(bytes(msg.payload))
    if reply is not None:
        link.send(mav.MAVLink_file_transfer_protocol_message(0, msg.get_srcSystem(), msg.get_srcComponent(), reply))


HANDLERS = {"FILE_TRANSFER_PROTOCOL": on_file_transfer}
