from pathlib import Path

import pytest
from fastapi.testclient import TestClient

import backend
from backend.service.app import create_app
from backend.service.errors import ControlError, ServiceError
from backend.service.worlds import UploadError

LOOPBACK_URL = "http://127.0.0.1"  # the service answers loopback host names only


def test_health_reports_ok_and_version(tmp_path: Path) -> None:
    with TestClient(create_app(tmp_path / "data"), base_url=LOOPBACK_URL) as client:
        response = client.get("/api/health")
    assert response.status_code == 200
    assert response.json() == {"status": "ok", "version": backend.__version__}
    assert (tmp_path / "data").is_dir()


def test_serves_the_built_frontend(tmp_path: Path) -> None:
    dist = tmp_path / "dist"
    dist.mkdir()
    (dist / "index.html").write_text("<title>EV3 SLAM test page</title>")
    with TestClient(
        create_app(tmp_path / "data", frontend_dist=dist), base_url=LOOPBACK_URL
    ) as client:
        page = client.get("/")
    assert page.status_code == 200
    assert "EV3 SLAM test page" in page.text


def test_explains_how_to_build_a_missing_frontend(tmp_path: Path) -> None:
    with TestClient(
        create_app(tmp_path / "data", frontend_dist=tmp_path / "nothing"), base_url=LOOPBACK_URL
    ) as client:
        page = client.get("/")
    assert page.status_code == 200
    assert "make run" in page.text


@pytest.mark.parametrize(
    "error",
    [
        ServiceError(429, "8 sessions are running, the limit"),
        ControlError(409, "the session is finished; reset it to run again"),
        ControlError(422, "unknown teleop command"),
        UploadError(415, "not an image"),
    ],
)
def test_a_refused_request_answers_its_status_and_detail(
    tmp_path: Path, error: ServiceError
) -> None:
    app = create_app(tmp_path / "data", frontend_dist=tmp_path / "nothing")

    def refuse() -> None:
        raise error

    app.add_api_route("/api/refuse", refuse)
    with TestClient(app, base_url=LOOPBACK_URL) as client:
        reply = client.get("/api/refuse")
    assert reply.status_code == error.status
    assert reply.json() == {"detail": error.detail}


def test_the_errors_take_status_then_detail_also_by_keyword() -> None:
    error = ControlError(status=422, detail="speed is a real-time factor >= 0")
    assert isinstance(error, ServiceError)
    assert (error.status, error.detail, str(error)) == (422, error.detail, error.detail)
