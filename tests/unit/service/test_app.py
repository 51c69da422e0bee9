from pathlib import Path

from fastapi.testclient import TestClient

import backend
from backend.service.app import create_app


def test_health_reports_ok_and_version(tmp_path: Path) -> None:
    with TestClient(create_app(tmp_path / "data")) as client:
        response = client.get("/api/health")
    assert response.status_code == 200
    assert response.json() == {"status": "ok", "version": backend.__version__}
    assert (tmp_path / "data").is_dir()


def test_serves_the_built_frontend(tmp_path: Path) -> None:
    dist = tmp_path / "dist"
    dist.mkdir()
    (dist / "index.html").write_text("<title>EV3 SLAM test page</title>")
    with TestClient(create_app(tmp_path / "data", frontend_dist=dist)) as client:
        page = client.get("/")
    assert page.status_code == 200
    assert "EV3 SLAM test page" in page.text


def test_explains_how_to_build_a_missing_frontend(tmp_path: Path) -> None:
    with TestClient(create_app(tmp_path / "data", frontend_dist=tmp_path / "nothing")) as client:
        page = client.get("/")
    assert page.status_code == 200
    assert "make run" in page.text
