"""The control socket over a real Unix domain socket: protocol, errors, bounded clients."""

from __future__ import annotations

import asyncio
import json
import os
import socket
import stat
import threading
from collections.abc import AsyncIterator, Mapping
from pathlib import Path
from typing import Any

import pytest

from qbotd.daemon import control_socket as cs
from qbotd.daemon.control_socket import ControlServer, DaemonNotRunning, RequestError, SocketInUseError


def handlers() -> dict[str, cs.Handler]:
    def echo(req: Mapping[str, Any]) -> Mapping[str, Any]:
        return {"echo": req.get("value"), "nan": float("nan")}

    def refuse(req: Mapping[str, Any]) -> Mapping[str, Any]:
        raise RequestError("not now")

    def broken(req: Mapping[str, Any]) -> Mapping[str, Any]:
        raise ZeroDivisionError("bug")

    return {"echo": echo, "refuse": refuse, "broken": broken}


@pytest.fixture
async def server(tmp_path: Path) -> AsyncIterator[ControlServer]:
    srv = ControlServer(tmp_path / "run" / "q.sock", handlers())
    await srv.start()
    task = asyncio.create_task(srv.serve_forever())
    yield srv
    task.cancel()
    await srv.close()


async def roundtrip(path: Path, raw: bytes) -> dict[str, Any]:
    reader, writer = await asyncio.open_unix_connection(str(path))
    writer.write(raw)
    await writer.drain()
    line = await asyncio.wait_for(reader.readline(), 5)
    writer.close()
    reply: dict[str, Any] = json.loads(line)
    return reply


async def test_socket_is_private_and_answers_requests(server: ControlServer) -> None:
    mode = stat.S_IMODE(os.stat(server.path).st_mode)
    assert mode == 0o600
    reply = await roundtrip(server.path, b'{"cmd": "echo", "value": 7, "id": "a1"}\n')
    assert reply == {"id": "a1", "ok": True, "result": {"echo": 7, "nan": None}}


@pytest.mark.parametrize(
    ("raw", "error"),
    [
        (b"not json\n", "malformed request"),
        (b"[1, 2]\n", "expected a JSON object"),
        (b'{"cmd": "launch"}\n', "unknown command 'launch'"),
        (b'{"nocmd": 1}\n', "unknown command None"),
        (b'{"cmd": "refuse"}\n', "not now"),
        (b'{"cmd": "broken"}\n', "internal error"),
        (b"\xff\xfe\n", "malformed request"),
        # within the line limit, past the JSON parser's recursion limit: a client's mistake, not
        # an "internal error" with a traceback in the daemon's log
        (b"[" * 2000 + b"]" * 2000 + b"\n", "malformed request: nested too deeply"),
    ],
)
async def test_bad_requests_get_error_replies(server: ControlServer, raw: bytes, error: str) -> None:
    reply = await roundtrip(server.path, raw)
    assert reply["ok"] is False
    assert error in reply["error"]
    # ... and the server still serves the next client.
    assert (await roundtrip(server.path, b'{"cmd": "echo", "value": 1}\n'))["ok"] is True


async def test_oversized_request_is_refused(server: ControlServer) -> None:
    reply = await roundtrip(server.path, b'{"cmd": "echo", "value": "' + b"x" * (cs.MAX_REQUEST_BYTES * 2) + b'"}\n')
    assert reply["ok"] is False and "too long" in reply["error"]


async def test_a_silent_client_does_not_block_others(server: ControlServer) -> None:
    silent = [await asyncio.open_unix_connection(str(server.path)) for _ in range(3)]
    half = silent[0][1]
    half.write(b'{"cmd": "ec')  # and never finishes the line
    await half.drain()
    for _ in range(5):
        assert (await roundtrip(server.path, b'{"cmd": "echo", "value": 2}\n'))["result"]["echo"] == 2
    for _, writer in silent:
        writer.close()


async def test_a_full_daemon_makes_room_for_a_new_client_instead_of_refusing_it(server: ControlServer) -> None:
    """16 idle clients once locked the operator out of ``qbotd mode stop``: now the client idle
    the longest is closed (and told why) so the newcomer is served."""
    held = [await asyncio.open_unix_connection(str(server.path)) for _ in range(cs.MAX_CLIENTS)]
    await asyncio.sleep(0.05)
    for _ in range(3):  # again and again: the way in stays open
        reply = await roundtrip(server.path, b'{"cmd": "echo", "value": 5}\n')
        assert reply == {"ok": True, "result": {"echo": 5, "nan": None}}
    first_reader = held[0][0]
    line = await asyncio.wait_for(first_reader.readline(), 5)
    assert json.loads(line) == {"ok": False, "error": "closed: idle while the daemon was full (reconnect)"}
    assert server.evicted_clients >= 1 and server.refused_clients == 0
    for _, w in held:
        w.close()


async def test_a_rate_limited_command_is_refused_cheaply_and_others_still_pass(tmp_path: Path) -> None:
    calls = 0

    def counted(req: Mapping[str, Any]) -> Mapping[str, Any]:
        nonlocal calls
        calls += 1
        return {"n": calls}

    srv = ControlServer(tmp_path / "rl.sock", {**handlers(), "status": counted}, rate_limits={"status": 5.0})
    await srv.start()
    task = asyncio.create_task(srv.serve_forever())
    try:
        reader, writer = await asyncio.open_unix_connection(str(srv.path))
        replies = []
        for _ in range(40):
            writer.write(b'{"cmd": "status"}\n{"cmd": "echo", "value": 1}\n')
            await writer.drain()
            replies.append(json.loads(await reader.readline()))
            echo = json.loads(await reader.readline())
            assert echo["ok"] and echo["result"]["echo"] == 1  # other commands are never limited
        refused = [r for r in replies if not r["ok"]]
        assert refused and all("rate limit (5 per second)" in r["error"] for r in refused)
        assert calls == len(replies) - len(refused) and calls <= 10  # the handler did not run for those
        writer.close()
    finally:
        task.cancel()
        await srv.close()


async def test_blocking_client_helper(server: ControlServer, tmp_path: Path) -> None:
    reply = await asyncio.to_thread(cs.request, server.path, {"cmd": "echo", "value": "hi"})
    assert reply["result"]["echo"] == "hi"
    with pytest.raises(DaemonNotRunning, match="no qbotd daemon is running"):
        cs.request(tmp_path / "absent.sock", {"cmd": "status"})


async def test_stale_socket_is_replaced_and_a_live_one_is_not(tmp_path: Path) -> None:
    path = tmp_path / "stale.sock"
    stale = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    stale.bind(str(path))
    stale.close()  # the file stays, nobody listens: a crashed daemon's leftover
    first = ControlServer(path, handlers())
    await first.start()
    second = ControlServer(path, handlers())
    with pytest.raises(SocketInUseError, match="already serving"):
        await second.start()
    await second.close()  # the refused one must not remove the live daemon's socket
    assert path.exists()
    await first.close()
    assert not path.exists()
    regular = tmp_path / "file.sock"
    regular.write_text("not a socket")
    with pytest.raises(SocketInUseError, match="not a socket"):
        await ControlServer(regular, handlers()).start()


def test_a_daemon_that_refuses_before_reading_is_an_error_not_success(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    # A full daemon answers "too many clients" and closes; a client whose request reaches the
    # closed connection gets EPIPE.  The CLI reads a BrokenPipeError as "stdout went away" and
    # exits 0, so `qbotd mode stop` must not leak one: it prints the daemon's reason, exit 1.
    from qbotd.cli import main

    path = tmp_path / "full.sock"
    listener = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    listener.bind(str(path))
    listener.listen()
    refused = threading.Event()

    def refuse_one() -> None:
        conn, _ = listener.accept()
        conn.send(b'{"ok": false, "error": "too many clients"}\n')  # not sendall: patched below
        conn.close()
        refused.set()

    thread = threading.Thread(target=refuse_one, daemon=True)
    thread.start()
    real_sendall = socket.socket.sendall

    def sendall_after_refusal(sock: socket.socket, data: Any, *args: Any) -> None:
        assert refused.wait(5), "the fake daemon never answered"
        real_sendall(sock, data, *args)  # a real EPIPE from the kernel

    monkeypatch.setattr(socket.socket, "sendall", sendall_after_refusal)
    try:
        code = main(["mode", "stop", "--socket", str(path)])
    finally:
        thread.join(5)
        listener.close()
    assert code == 1
    assert capsys.readouterr().err.strip() == "qbotd: error: too many clients"


@pytest.mark.parametrize("make", [lambda tmp: tmp / ("a" * 120 + ".sock"), lambda tmp: tmp / "file" / "q.sock"])
def test_an_unusable_socket_path_is_one_line_not_a_traceback(
    tmp_path: Path, make: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    from qbotd.cli import main

    (tmp_path / "file").write_text("a file, not a directory")
    path = make(tmp_path)
    with pytest.raises(DaemonNotRunning, match=f"cannot connect to {path}"):
        cs.request(path, {"cmd": "status"})
    assert main(["status", "--socket", str(path)]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"qbotd: error: cannot connect to {path}: ") and "\n" not in err


async def test_a_socket_we_may_not_connect_to_is_not_removed(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    # Another user's daemon (mode 0600): connecting is refused with EACCES, which used to be taken
    # for a stale file and unlinked, leaving that daemon unreachable.  (Faked: root may connect.)
    path = tmp_path / "theirs.sock"
    live = socket.socket(socket.AF_UNIX, socket.SOCK_STREAM)
    live.bind(str(path))
    live.listen()
    real_connect = socket.socket.connect

    def connect(sock: socket.socket, address: Any) -> None:
        if address == str(path):
            raise PermissionError(13, "Permission denied")
        real_connect(sock, address)

    monkeypatch.setattr(socket.socket, "connect", connect)
    try:
        with pytest.raises(SocketInUseError, match="belongs to another user"):
            await ControlServer(path, handlers()).start()
        assert path.exists()
    finally:
        live.close()


@pytest.mark.parametrize("make", [lambda tmp: tmp / ("a" * 120 + ".sock"), lambda tmp: tmp / "file" / "q.sock"])
def test_a_daemon_on_an_unusable_socket_path_names_it_and_exits_2(tmp_path: Path, make: Any) -> None:
    import subprocess
    import sys

    (tmp_path / "file").write_text("")
    path = make(tmp_path)
    proc = subprocess.run(
        [sys.executable, "-m", "qbotd", "run", "--driver", "fake", "--socket", str(path)],
        capture_output=True, text=True, timeout=60,
    )
    assert proc.returncode == 2, proc.stderr
    assert str(path) in proc.stderr and "Traceback" not in proc.stderr
