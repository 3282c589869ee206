"""Sign-in: the users file (wispsim/users.py, `wispsim add-user`), the Panel login provider
(wispsim/login.py) behind docker/serve.sh, and the `panel serve` arguments serve.sh builds for each
WISPSIM_AUTH setting."""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.parse
from pathlib import Path

import pytest

from signin import check_basic_sign_in, request
from wispsim.users import UsersFileError, add_user, check_login, hash_password, read_users, verify_password

ROOT = Path(__file__).resolve().parents[1]
SERVE = ROOT / "docker" / "serve.sh"
VENV_BIN = Path(sys.executable).parent
SECRET = "s" * 40


def test_hashes_are_salted_scrypt_and_verify():
    a, b = hash_password("correct horse"), hash_password("correct horse")
    assert a != b and a.startswith("scrypt$16384$8$1$") and "correct" not in a
    assert verify_password("correct horse", a) and not verify_password("correct horsE", a)
    with pytest.raises(UsersFileError, match="password: 3 characters; use 8"):
        hash_password("abc")


def test_add_user_writes_hashes_only_and_replaces_a_password(tmp_path):
    path = tmp_path / "users"
    assert add_user(path, "ada", "first password") is True
    assert add_user(path, "bob", "bob's password") is True
    assert add_user(path, "ada", "second password") is False
    text = path.read_text()
    assert "password" not in text and text.count("\n") == 2
    users = read_users(path)
    assert set(users) == {"ada", "bob"}
    assert check_login(users, "ada", "second password") and not check_login(users, "ada", "first password")
    assert not check_login(users, "carol", "second password")
    with pytest.raises(UsersFileError, match="user name 'a b'"):
        add_user(path, "a b", "long enough")
    path.write_text(text + "broken line\n")
    with pytest.raises(UsersFileError, match="line 3"):
        read_users(path)


def test_add_user_command_reads_the_password_from_stdin(tmp_path):
    path = tmp_path / "users"
    r = subprocess.run([sys.executable, "-m", "wispsim", "add-user", str(path), "ada"], input="a long password\n",
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0 and "added ada" in r.stdout, r.stderr
    assert check_login(read_users(path), "ada", "a long password") and "long" not in path.read_text()
    r = subprocess.run([sys.executable, "-m", "wispsim", "add-user", str(path), "bob"], input="short\n",
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "password: 5 characters" in r.stderr


# ---- what serve.sh passes to panel ----------------------------------------------------------------
def _serve_args(tmp_path, **env) -> tuple[int, list[str], dict, str]:
    """Run serve.sh with a stand-in `panel` that records its arguments and the PANEL_* environment."""
    stub = tmp_path / "bin"
    stub.mkdir(exist_ok=True)
    record = tmp_path / "panel-call.json"
    (stub / "panel").write_text(f"#!{sys.executable}\nimport json, os, sys\n"
                                f"json.dump({{'argv': sys.argv[1:], 'env': {{k: v for k, v in os.environ.items() "
                                f"if k.startswith(('PANEL_', 'WISPSIM_USERS'))}}}}, open({str(record)!r}, 'w'))\n")
    (stub / "panel").chmod(0o755)
    base = {k: v for k, v in os.environ.items() if not k.startswith(("WISPSIM_", "PANEL_", "BOKEH_"))}
    base["PATH"] = f"{stub}{os.pathsep}{VENV_BIN}{os.pathsep}{os.environ['PATH']}"
    proc = subprocess.run([str(SERVE)], cwd=ROOT, env={**base, **env}, capture_output=True, text=True, timeout=60)
    if proc.returncode or not record.exists():
        return proc.returncode, [], {}, proc.stderr
    call = json.loads(record.read_text())
    record.unlink()
    return proc.returncode, call["argv"], call["env"], proc.stderr


def test_serve_without_auth_passes_no_auth_flags(tmp_path):
    rc, argv, env, err = _serve_args(tmp_path)
    assert rc == 0, err
    assert not [a for a in argv if a.startswith(("--oauth", "--basic", "--cookie", "--logout"))]
    assert not env


def test_serve_basic_uses_the_users_file_provider(tmp_path):
    users = tmp_path / "users"
    add_user(users, "ada", "a long password")
    rc, argv, env, err = _serve_args(tmp_path, WISPSIM_AUTH="basic", WISPSIM_USERS_FILE=str(users),
                                     WISPSIM_COOKIE_SECRET=SECRET)
    assert rc == 0, err
    assert "--oauth-provider=wispsim-users" in argv
    assert any(a.startswith("--basic-login-template=") and a.endswith("docker/login.html") for a in argv)
    assert env == {"PANEL_COOKIE_SECRET": SECRET, "WISPSIM_USERS_FILE": str(users)}
    assert SECRET not in " ".join(argv), "secrets must not be on the command line"


def test_serve_oauth_generic_oidc(tmp_path):
    oidc = {"WISPSIM_OAUTH_AUTHORIZE_URL": "https://id.example.org/auth",
            "WISPSIM_OAUTH_TOKEN_URL": "https://id.example.org/token",
            "WISPSIM_OAUTH_USER_URL": "https://id.example.org/userinfo"}
    rc, argv, env, err = _serve_args(tmp_path, WISPSIM_AUTH="oauth", WISPSIM_COOKIE_SECRET=SECRET,
                                     WISPSIM_OAUTH_KEY="wispsim-client", WISPSIM_OAUTH_SECRET="client-secret",
                                     WISPSIM_OAUTH_REDIRECT_URI="https://wispsim.example.org/login",
                                     WISPSIM_OAUTH_USER_KEY="preferred_username", **oidc)
    assert rc == 0, err
    assert "--oauth-provider=generic" in argv and any(a.startswith("--oauth-error-template=") for a in argv)
    assert env == {"PANEL_COOKIE_SECRET": SECRET, "PANEL_OAUTH_KEY": "wispsim-client",
                   "PANEL_OAUTH_SECRET": "client-secret", "PANEL_OAUTH_REDIRECT_URI": "https://wispsim.example.org/login",
                   "PANEL_OAUTH_AUTHORIZE_URL": oidc["WISPSIM_OAUTH_AUTHORIZE_URL"],
                   "PANEL_OAUTH_TOKEN_URL": oidc["WISPSIM_OAUTH_TOKEN_URL"],
                   "PANEL_OAUTH_USER_URL": oidc["WISPSIM_OAUTH_USER_URL"], "PANEL_OAUTH_JWT_USER": "preferred_username"}
    assert "client-secret" not in " ".join(argv)
    rc, argv, env, err = _serve_args(tmp_path, WISPSIM_AUTH="oauth", WISPSIM_COOKIE_SECRET=SECRET,
                                     WISPSIM_OAUTH_PROVIDER="github", WISPSIM_OAUTH_KEY="k", WISPSIM_OAUTH_SECRET="s",
                                     WISPSIM_OAUTH_REDIRECT_URI="https://wispsim.example.org/login")
    assert rc == 0 and "--oauth-provider=github" in argv, err


@pytest.mark.parametrize("env, message", [
    ({"WISPSIM_AUTH": "ldap"}, "WISPSIM_AUTH must be none, basic or oauth, got 'ldap'"),
    ({"WISPSIM_AUTH": "basic"}, "needs WISPSIM_COOKIE_SECRET"),
    ({"WISPSIM_AUTH": "basic", "WISPSIM_COOKIE_SECRET": "short"}, "at least 32 characters, got 5"),
    ({"WISPSIM_AUTH": "basic", "WISPSIM_COOKIE_SECRET": SECRET, "WISPSIM_USERS_FILE": "/nonexistent/users"},
     "WISPSIM_USERS_FILE '/nonexistent/users' is not a readable file"),
    ({"WISPSIM_AUTH": "oauth", "WISPSIM_COOKIE_SECRET": SECRET}, "needs WISPSIM_OAUTH_KEY"),
    ({"WISPSIM_AUTH": "oauth", "WISPSIM_COOKIE_SECRET": SECRET, "WISPSIM_OAUTH_KEY": "k", "WISPSIM_OAUTH_SECRET": "s",
      "WISPSIM_OAUTH_REDIRECT_URI": "https://x/login"}, "needs WISPSIM_OAUTH_AUTHORIZE_URL"),
    ({"WISPSIM_AUTH": "oauth", "WISPSIM_COOKIE_SECRET": SECRET, "WISPSIM_OAUTH_PROVIDER": "myspace"},
     "WISPSIM_OAUTH_PROVIDER must be one of"),
])
def test_serve_refuses_incomplete_auth_settings(tmp_path, env, message):
    rc, _, _, err = _serve_args(tmp_path, **env)
    assert rc == 64 and message in err, err


def test_serve_refuses_an_empty_or_broken_users_file(tmp_path):
    users = tmp_path / "users"
    users.write_text("# nobody yet\n")
    rc, _, _, err = _serve_args(tmp_path, WISPSIM_AUTH="basic", WISPSIM_COOKIE_SECRET=SECRET,
                                WISPSIM_USERS_FILE=str(users))
    assert rc == 64 and "lists no user" in err, err
    users.write_text("ada:plaintext-password\n")
    rc, _, _, err = _serve_args(tmp_path, WISPSIM_AUTH="basic", WISPSIM_COOKIE_SECRET=SECRET,
                                WISPSIM_USERS_FILE=str(users))
    assert rc == 64 and "line 1 (user 'ada')" in err, err


# ---- the real server ------------------------------------------------------------------------------
def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _serve(tmp_path, **env):
    port = _free_port()
    base = {k: v for k, v in os.environ.items() if not k.startswith(("WISPSIM_", "PANEL_", "BOKEH_"))}
    base.update(PATH=f"{VENV_BIN}{os.pathsep}{os.environ['PATH']}", WISPSIM_ADDRESS="127.0.0.1",
                WISPSIM_PORT=str(port), WISPSIM_ALLOW_WEBSOCKET_ORIGIN=f"127.0.0.1:{port}",
                WISPSIM_LIBRARY=str(tmp_path / "lib.sqlite3"), WISPSIM_CACHE=str(tmp_path / "cache"), **env)
    log = open(tmp_path / "serve.log", "w+")
    proc = subprocess.Popen([str(SERVE)], cwd=ROOT, env=base, stdout=log, stderr=subprocess.STDOUT,
                            start_new_session=True)
    deadline = time.monotonic() + 60
    while True:
        try:
            if request(port, "GET", "/liveness")[0] == 200:
                break
        except OSError:
            pass
        if proc.poll() is not None or time.monotonic() > deadline:
            log.seek(0)
            os.killpg(proc.pid, signal.SIGKILL) if proc.poll() is None else None
            pytest.fail(f"server did not come up:\n{log.read()}")
        time.sleep(0.3)
    return proc, port, log


def _stop(proc, log):
    if proc.poll() is None:
        os.killpg(proc.pid, signal.SIGTERM)
        try:
            proc.wait(10)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)
    log.close()


def test_basic_sign_in_guards_the_page_and_the_websocket(tmp_path):
    users = tmp_path / "users"
    add_user(users, "ada", "a long password")
    proc, port, log = _serve(tmp_path, WISPSIM_AUTH="basic", WISPSIM_USERS_FILE=str(users),
                             WISPSIM_COOKIE_SECRET=SECRET)
    try:
        check_basic_sign_in(port, "ada", "a long password", f"http://127.0.0.1:{port}")
        log.seek(0)
        text = log.read()
        assert "sign-in refused for 'nobody-ada'" in text and "a long password" not in text
    finally:
        _stop(proc, log)


def test_oauth_generic_sends_the_browser_to_the_provider(tmp_path):
    proc, port, log = _serve(tmp_path, WISPSIM_AUTH="oauth", WISPSIM_COOKIE_SECRET=SECRET,
                             WISPSIM_OAUTH_KEY="wispsim-client", WISPSIM_OAUTH_SECRET="client-secret",
                             WISPSIM_OAUTH_REDIRECT_URI="https://wispsim.example.org/login",
                             WISPSIM_OAUTH_AUTHORIZE_URL="https://id.example.org/auth",
                             WISPSIM_OAUTH_TOKEN_URL="https://id.example.org/token",
                             WISPSIM_OAUTH_USER_URL="https://id.example.org/userinfo")
    try:
        status, location, _, _ = request(port, "GET", "/app")
        assert status == 302 and urllib.parse.urlparse(urllib.parse.urljoin("/app", location)).path == "/login"
        status, location, _, _ = request(port, "GET", "/login")  # no network: only the redirect is checked
        url = urllib.parse.urlparse(location)
        q = urllib.parse.parse_qs(url.query)
        assert status == 302 and f"{url.scheme}://{url.netloc}{url.path}" == "https://id.example.org/auth", location
        assert q["client_id"] == ["wispsim-client"] and q["response_type"] == ["code"]
        assert q["redirect_uri"] == ["https://wispsim.example.org/login"] and q["state"]
        assert "client-secret" not in location
        assert request(port, "GET", "/liveness")[0] == 200
    finally:
        _stop(proc, log)


@pytest.mark.parametrize("first", ["wispsim.login", "panel.auth"])
def test_the_provider_registers_whichever_module_is_imported_first(first):
    code = (f"import {first}; import panel.auth as a, wispsim.login as l; "
            "assert a.AUTH_PROVIDERS['wispsim-users'] is l.UsersFileLoginHandler")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert r.returncode == 0, r.stderr
