"""Headless Debian Chromium driven by Playwright, logged in to a test server."""

import contextlib
import os
import shutil

ARTIFACTS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "artifacts", "screenshots")
CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
# the closed network refuses Chromium's background connections; swiftshader gives WebGL without a GPU
FLAGS = ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--use-gl=swiftshader", "--enable-unsafe-swiftshader"]


def open_settings(page):
    """OctoPrint's settings dialog, on the plugin's page."""
    page.click("#navbar_settings")
    page.wait_for_selector("#settings_dialog", state="visible", timeout=30000)
    page.click("#settings_plugin_magnetophoretic_link a")
    page.wait_for_selector("#magnetophoretic_settings", state="visible", timeout=30000)


@contextlib.contextmanager
def logged_in_page(browser, server, user="admin", viewport=(1400, 1000)):
    os.makedirs(ARTIFACTS, exist_ok=True)
    context = browser.new_context(viewport={"width": viewport[0], "height": viewport[1]})
    page = context.new_page()
    page.errors = []
    page.on("pageerror", lambda exc: page.errors.append(str(exc)))
    page.goto(server.url + "/", wait_until="domcontentloaded")
    page.wait_for_selector("#login-user", timeout=60000)
    page.fill("#login-user", user)
    page.fill("#login-password", "test")
    page.click("#login-button")
    page.wait_for_selector("#navbar_settings", timeout=60000)
    page.wait_for_function("() => window.OctoPrint && OctoPrint.coreui && OctoPrint.coreui.startedUp", timeout=60000)
    try:
        yield page
    finally:
        context.close()
