"""Signing in: a page opened without the server's link says how to sign in; the link signs in,
and the token leaves the address bar."""

from __future__ import annotations

from typing import TYPE_CHECKING

import pytest
from playwright.sync_api import Browser, expect

if TYPE_CHECKING:
    from tests.e2e.conftest import LiveServer

pytestmark = pytest.mark.e2e


def test_the_printed_link_signs_in_and_a_bare_page_says_how(
    browser: Browser, live_server: LiveServer
) -> None:
    context = browser.new_context(base_url=live_server.url)  # no cookie: a new browser
    try:
        page = context.new_page()
        page.goto("/")
        sign_in = page.get_by_test_id("sign-in")
        expect(sign_in).to_be_visible()
        expect(sign_in).to_contain_text("?token=")
        assert page.request.get("/api/worlds").status == 401

        page.goto(f"/?token={live_server.token}")
        expect(page).to_have_url(f"{live_server.url}/")  # the token is gone from the address
        expect(page.get_by_test_id("sign-in")).to_be_hidden()
        expect(page.get_by_test_id("world-gallery").get_by_role("option").first).to_be_visible()
        cookie = next(c for c in context.cookies() if c["name"] == "ev3slam_token")
        assert cookie["httpOnly"] and cookie["sameSite"] == "Strict"
    finally:
        context.close()
