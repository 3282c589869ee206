"""Drive a server's basic sign-in over raw HTTP (no redirects followed), as a browser would; used by
the dev-venv test (test_auth.py) and the container test (test_docker.py)."""

from __future__ import annotations

import asyncio
import base64
import html as html_lib
import http.client
import json
import os
import re
import socket
import urllib.parse

EXTERNAL = re.compile(r"(?:https?:)?//([A-Za-z0-9.-]+\.[A-Za-z]{2,})[/:\"']")


def request(port: int, method: str, path: str, body: str | None = None, cookie: str | None = None):
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=90)
    headers = {"Content-Type": "application/x-www-form-urlencoded"} if body is not None else {}
    if cookie:
        headers["Cookie"] = cookie
    conn.request(method, path, body=body, headers=headers)
    r = conn.getresponse()
    data = r.read().decode("utf-8", "replace")
    conn.close()
    return r.status, r.getheader("Location") or "", r.msg.get_all("Set-Cookie") or [], data


def ws_open(port: int, origin: str, token: str, cookie: str | None = None) -> tuple[int, str, socket.socket]:
    """The app's websocket handshake on a new connection, left open (a session the server holds):
    the status, the response head and the socket."""
    key = base64.b64encode(os.urandom(16)).decode()
    req = (f"GET /app/ws HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
           f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\nOrigin: {origin}\r\n"
           f"Sec-WebSocket-Protocol: bokeh, {token}\r\n" + (f"Cookie: {cookie}\r\n" if cookie else "") + "\r\n")
    s = socket.create_connection(("127.0.0.1", port), timeout=30)
    try:
        s.sendall(req.encode())
        data = b""
        while b"\r\n\r\n" not in data:
            chunk = s.recv(4096)
            if not chunk:
                break
            data += chunk
        head = data.split(b"\r\n\r\n")[0].decode("latin-1")
        return int(head.split()[1]), head, s
    except BaseException:
        s.close()
        raise


def ws_handshake(port: int, origin: str, token: str, cookie: str | None = None) -> tuple[int, str]:
    """The handshake's status and response head; the connection is closed."""
    status, head, s = ws_open(port, origin, token, cookie)
    s.close()
    return status, head


def pull_document(port: int, origin: str, token: str, cookie: str) -> str:
    """The session's document as the browser receives it: Bokeh's PULL-DOC-REPLY content and the
    PATCH-DOC contents pushed before it (JSON texts, one per line)."""
    from tornado.httpclient import HTTPRequest
    from tornado.websocket import websocket_connect

    async def pull():
        req = HTTPRequest(f"ws://127.0.0.1:{port}/app/ws", headers={"Cookie": cookie, "Origin": origin},
                          request_timeout=90)
        ws = await websocket_connect(req, subprotocols=["bokeh", token])
        try:
            for _ in range(3):  # the server's ACK: header, metadata, content
                await ws.read_message()
            for frame in ('{"msgid": "1", "msgtype": "PULL-DOC-REQ"}', "{}", "{}"):
                await ws.write_message(frame)
            # the server may push the parts of the page it builds meanwhile (PATCH-DOC) before the
            # reply; the browser gets both, and so does the check
            received = []
            while True:
                header = json.loads(await ws.read_message())
                await ws.read_message()  # metadata
                received.append(await ws.read_message())
                for _ in range(2 * header.get("num_buffers", 0)):  # each buffer: its header, its payload
                    await ws.read_message()
                if header["msgtype"] == "PULL-DOC-REPLY":
                    return "\n".join(received)
                assert header["msgtype"] == "PATCH-DOC", header
        finally:
            ws.close()

    return asyncio.run(asyncio.wait_for(pull(), 120))


def _cookies(set_cookies: list[str]) -> dict[str, str]:
    return dict(c.split(";", 1)[0].split("=", 1) for c in set_cookies)


def check_basic_sign_in(port: int, user: str, password: str, origin: str) -> None:
    """The health check is open; the page and its websocket need a sign-in; a wrong password and an
    unknown user get the same refusal; the right one gets a session showing the user's name."""
    status, _, _, body = request(port, "GET", "/liveness")
    assert status == 200 and "true" in body, (status, body)

    status, location, _, _ = request(port, "GET", "/app")
    assert status == 302 and urllib.parse.urlparse(urllib.parse.urljoin("/app", location)).path == "/login", (status, location)
    status, _, _, page = request(port, "GET", "/login")
    assert status == 200 and 'name="password"' in page
    assert not set(EXTERNAL.findall(page)), f"the sign-in page references {EXTERNAL.findall(page)}"

    refusals = []
    for name, pw in ((user, password + "x"), ("nobody-" + user, password), (user, "")):
        status, location, cookies, _ = request(port, "POST", "/login",
                                               urllib.parse.urlencode({"username": name, "password": pw}))
        assert status == 302 and "user" not in _cookies(cookies), (name, status, cookies)
        refusals.append(urllib.parse.parse_qs(urllib.parse.urlparse(location).query).get("error"))
    assert refusals[0] == refusals[1] == refusals[2] == ["Invalid username or password!"], refusals

    status, location, cookies, _ = request(port, "POST", "/login",
                                           urllib.parse.urlencode({"username": user, "password": password}))
    jar = _cookies(cookies)
    assert status == 302 and "user" in jar, (status, location, cookies)
    cookie = "; ".join(f"{k}={v}" for k, v in jar.items())
    status, _, _, html = request(port, "GET", "/app", cookie=cookie)
    assert status == 200
    token = re.search(r'"token":\s*"([^"]+)"', html).group(1)
    assert ws_handshake(port, origin, token, cookie)[0] == 101
    doc = pull_document(port, origin, token, cookie)
    assert f"Signed in as <b>{user}</b>" in html_lib.unescape(doc), "the header does not show the signed-in user"
    status, head = ws_handshake(port, origin, token)  # the same session token, without the cookie
    assert status != 101, head
    forged = "user=" + base64.b64encode(user.encode()).decode()  # an unsigned cookie is not a sign-in
    assert request(port, "GET", "/app", cookie=forged)[0] == 302
