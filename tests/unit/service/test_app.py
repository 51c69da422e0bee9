import re
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

import backend
from backend.service.access import AccessPolicy, new_token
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


def built_docs(tmp_path: Path) -> Path:
    """A frontend build holding stand-ins for Swagger UI's files, as frontend/build.mjs copies."""
    dist = tmp_path / "dist"
    assets = dist / "docs-assets"
    assets.mkdir(parents=True)
    (assets / "swagger-ui-bundle.js").write_text("window.SwaggerUIBundle = () => ({});")
    (assets / "swagger-ui.css").write_text("body { margin: 0 }")
    (assets / "favicon-32x32.png").write_bytes(b"\x89PNG\r\n\x1a\n")
    return dist


def referenced_urls(html: str) -> list[str]:
    """Every src=, href= and the schema's url: in a page."""
    found = re.findall(r"""(?:src|href)="([^"]*)"|url: '([^']*)'""", html)
    return [attribute or schema for attribute, schema in found]


def test_docs_load_swagger_ui_from_this_server_only(tmp_path: Path) -> None:
    app = create_app(tmp_path / "data", frontend_dist=built_docs(tmp_path))
    with TestClient(app, base_url=LOOPBACK_URL) as client:
        page = client.get("/docs")
        assert page.status_code == 200
        assert "SwaggerUIBundle(" in page.text
        urls = referenced_urls(page.text)
        assert {"/docs-assets/swagger-ui-bundle.js", "/docs-assets/swagger-ui.css"} <= set(urls)
        assert "/openapi.json" in urls
        for url in urls:  # same origin: a path on this server, no scheme, no //host
            assert url.startswith("/") and not url.startswith("//"), url
            assert client.get(url).status_code == 200, url
        assert "validator.swagger.io" not in page.text
        assert '"validatorUrl": null' in page.text  # Swagger UI's default would call out
        assert client.get("/redoc").status_code == 404  # ReDoc is off: it needs a CDN


def test_docs_explain_how_to_build_them_when_the_frontend_is_not_built(tmp_path: Path) -> None:
    app = create_app(tmp_path / "data", frontend_dist=tmp_path / "nothing")
    with TestClient(app, base_url=LOOPBACK_URL) as client:
        page = client.get("/docs")
        assert page.status_code == 200
        assert "make run" in page.text and "/openapi.json" in page.text
        assert "SwaggerUIBundle" not in page.text  # nothing that would load from elsewhere
        assert referenced_urls(page.text) == ["/openapi.json"]
        assert client.get("/openapi.json").status_code == 200


def test_docs_and_their_files_need_no_token(tmp_path: Path) -> None:
    app = create_app(
        tmp_path / "data",
        frontend_dist=built_docs(tmp_path),
        access=AccessPolicy(token=new_token()),
    )
    with TestClient(app, base_url=LOOPBACK_URL) as client:
        assert client.get("/api/sessions").status_code == 401  # the API does
        for url in ("/docs", "/docs-assets/swagger-ui-bundle.js", "/openapi.json"):
            assert client.get(url).status_code == 200, url
