"""Who may use the service (backend.service.access, docs/security.md), probed as an attacker
would: no token, a wrong one, a rebound host name, another site's page, over REST and
WebSocket; and the sign-in link that swaps the token for a cookie."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from backend.cli import main as cli
from backend.service.access import TOKEN_COOKIE, AccessPolicy, load_or_create_token, new_token
from backend.service.app import create_app

SERVER = "http://127.0.0.1:8000"
TOKEN = new_token()
BEARER = {"Authorization": f"Bearer {TOKEN}"}
SESSION = {"world_id": "arena", "particles": 10, "max_steps": 5}


@pytest.fixture
def client(tmp_path: Path) -> Iterator[TestClient]:
    app = create_app(
        tmp_path / "data", tmp_path / "none", access=AccessPolicy.for_bind("127.0.0.1", TOKEN)
    )
    with TestClient(app, base_url=SERVER) as c:
        yield c


def test_without_the_token_only_health_and_the_page_answer(client: TestClient) -> None:
    assert client.get("/api/health").status_code == 200
    assert client.get("/").status_code == 200  # the page itself, which then says how to sign in
    for method, path in [
        ("GET", "/api/worlds"),
        ("GET", "/api/sessions"),
        ("POST", "/api/sessions"),
    ]:
        reply = client.request(method, path, json=SESSION)
        assert reply.status_code == 401, (method, path)
        assert "sign in" in reply.json()["detail"]
    wrong = client.get("/api/worlds", headers={"Authorization": f"Bearer {new_token()}"})
    assert wrong.status_code == 401
    assert client.get("/api/sessions", headers=BEARER).json() == []  # nothing was created


def test_the_bearer_token_or_the_cookie_lets_a_client_in(client: TestClient) -> None:
    assert client.get("/api/worlds", headers=BEARER).status_code == 200
    created = client.post("/api/sessions", json=SESSION, headers=BEARER)
    assert created.status_code == 201
    client.cookies.set(TOKEN_COOKIE, TOKEN)
    assert client.get(f"/api/sessions/{created.json()['id']}").status_code == 200


def test_the_sign_in_link_sets_a_strict_http_only_cookie_and_drops_the_token(
    client: TestClient,
) -> None:
    reply = client.get(f"/?session=abc&token={TOKEN}", follow_redirects=False)
    assert reply.status_code == 303 and reply.headers["location"] == "/?session=abc"
    cookie = reply.headers["set-cookie"]
    assert f"{TOKEN_COOKIE}={TOKEN}" in cookie
    assert "httponly" in cookie.lower() and "samesite=strict" in cookie.lower()
    assert client.get("/api/worlds").status_code == 200  # the client kept the cookie
    wrong = TestClient(client.app, base_url=SERVER).get(
        f"/?token={new_token()}", follow_redirects=False
    )
    assert wrong.status_code == 401 and "set-cookie" not in wrong.headers


def test_a_foreign_host_name_is_refused_even_with_the_token(client: TestClient) -> None:
    """DNS rebinding: attacker.example resolves to 127.0.0.1, the browser sends its name."""
    reply = client.post(
        "/api/sessions", json=SESSION, headers={**BEARER, "Host": "attacker.example"}
    )
    assert reply.status_code == 421 and "attacker.example" in reply.json()["detail"]
    for host in ("localhost:8000", "127.0.0.1:8000", "[::1]:8000"):
        assert client.get("/api/worlds", headers={**BEARER, "Host": host}).status_code == 200
    assert client.get("/api/sessions", headers=BEARER).json() == []


def test_another_sites_page_cannot_write_or_open_a_stream(client: TestClient) -> None:
    """CSRF: the browser sends the cookie with another site's request, and its Origin."""
    client.cookies.set(TOKEN_COOKIE, TOKEN)
    evil = {"Origin": "http://evil.example"}
    reply = client.post("/api/sessions", json=SESSION, headers=evil)
    assert reply.status_code == 403 and "evil.example" in reply.json()["detail"]
    upload = client.post(
        "/api/worlds", files={"image": ("x.png", b"\x89PNG", "image/png")}, headers=evil
    )
    assert upload.status_code == 403
    assert client.get("/api/sessions").json() == []
    assert client.get("/api/worlds", headers=evil).status_code == 200  # reading is no harm
    created = client.post("/api/sessions", json=SESSION, headers={"Origin": SERVER})
    assert created.status_code == 201  # the dashboard's own page
    stream = f"ws://127.0.0.1:8000/ws/sessions/{created.json()['id']}"
    with (
        pytest.raises(WebSocketDisconnect) as refused,
        client.websocket_connect(stream, headers=evil),
    ):
        pass
    assert refused.value.code == 1008
    with client.websocket_connect(stream, headers={"Origin": SERVER}) as ws:
        assert ws.receive_bytes()  # the first frame: the snapshot


def test_a_stream_needs_the_token(client: TestClient) -> None:
    created = client.post("/api/sessions", json=SESSION, headers=BEARER).json()["id"]
    stream = f"ws://127.0.0.1:8000/ws/sessions/{created}"
    with pytest.raises(WebSocketDisconnect) as refused, client.websocket_connect(stream):
        pass
    assert refused.value.code == 1008 and "sign in" in refused.value.reason


def test_allowed_host_names_are_answered(tmp_path: Path) -> None:
    policy = AccessPolicy.for_bind("0.0.0.0", TOKEN, ["ev3lab.local"])
    app = create_app(tmp_path / "data", tmp_path / "none", access=policy)
    with TestClient(app, base_url="http://ev3lab.local:8000") as c:
        assert c.get("/api/worlds", headers=BEARER).status_code == 200
        other = c.get("/api/worlds", headers={**BEARER, "Host": "other.local:8000"})
        assert other.status_code == 421


def test_the_token_is_made_once_private_and_short_ones_are_refused(tmp_path: Path) -> None:
    token = load_or_create_token(tmp_path / "data")
    assert load_or_create_token(tmp_path / "data") == token and len(token) >= 16
    assert (tmp_path / "data" / "token").stat().st_mode & 0o777 == 0o600
    with pytest.raises(ValueError, match="at least 16"):
        AccessPolicy(token="a")


@pytest.mark.parametrize(
    ("flags", "said"),
    [
        (["--host", "0.0.0.0", "--no-auth"], "only on a loopback address"),
        (["--token", "a"], "at least 16"),
        (["--no-auth", "--token", TOKEN], "contradict"),
    ],
)
def test_serve_refuses_an_open_or_weak_setup(
    flags: list[str], said: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    assert cli(["serve", "--data-dir", str(tmp_path / "data"), *flags]) == 2
    assert said in capsys.readouterr().out
