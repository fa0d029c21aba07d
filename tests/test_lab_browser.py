"""The lab in a real browser: headless Chromium (Debian's chromium and chromium-driver) driven by
Selenium against the server run by uvicorn. The page shows phongfit's frames, a slider and a drag
on the image change them (each frame equal to phongfit.render of the state within one 8-bit step),
and the browser's console stays free of errors."""

import base64
import os
import pathlib
import shutil
import socket
import threading
import time
import urllib.request

import numpy as np
import pytest

import phongfit
from phongfit import internals

webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is not installed (the test extra)")
from selenium.webdriver.chrome.service import Service  # noqa: E402
from selenium.webdriver.common.action_chains import ActionChains  # noqa: E402
from selenium.webdriver.common.by import By  # noqa: E402
from selenium.webdriver.common.keys import Keys  # noqa: E402
from selenium.webdriver.support.ui import WebDriverWait  # noqa: E402

pytestmark = pytest.mark.browser

CHROMEDRIVER = "/usr/bin/chromedriver"
SHOTS = os.environ.get("PHONGFIT_LAB_SCREENSHOTS")  # a folder to keep the page's screenshots in


def _serve(scene):
    """The lab of `scene` served by uvicorn on a free port: its URL, and how to stop it."""
    import uvicorn

    from phongfit.tools.lab.server import make_app

    listener = socket.socket()
    listener.bind(("127.0.0.1", 0))
    port = listener.getsockname()[1]
    server = uvicorn.Server(uvicorn.Config(make_app(scene), log_level="warning"))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [listener]}, daemon=True)
    thread.start()
    while not server.started:
        time.sleep(0.05)

    def stop():
        server.should_exit = True
        thread.join(10)

    return f"http://127.0.0.1:{port}/", stop


@pytest.fixture(scope="module")
def server():
    url, stop = _serve(phongfit.default_scene())
    yield url
    stop()


@pytest.fixture(scope="module")
def browser():
    if not (shutil.which("chromium") and pathlib.Path(CHROMEDRIVER).exists()):
        pytest.skip("needs Debian's chromium and chromium-driver (apt-get install -y chromium chromium-driver)")
    options = webdriver.ChromeOptions()
    for flag in ("--headless=new", "--no-sandbox", "--disable-gpu", "--window-size=1400,1000"):
        options.add_argument(flag)
    options.binary_location = shutil.which("chromium")
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=options)
    yield driver
    driver.quit()


def shown(driver) -> np.ndarray:
    """The frame the page shows, as uint8 RGBA, read back through a canvas."""
    data = driver.execute_script(
        """const img = document.getElementById('frame');
        const c = document.createElement('canvas'); c.width = img.naturalWidth; c.height = img.naturalHeight;
        c.getContext('2d').drawImage(img, 0, 0);
        return c.toDataURL('image/png').split(',')[1];"""
    )
    import tempfile

    with tempfile.NamedTemporaryFile(suffix=".png") as f:
        f.write(base64.b64decode(data))
        f.flush()
        return np.round(phongfit.read_image(f.name) * 255).astype(np.int16)


def wait_frames(driver, count: int) -> None:
    WebDriverWait(driver, 60).until(
        lambda d: d.execute_script("return window.lab && window.lab.frames >= arguments[0] && !window.lab.busy", count)
    )
    WebDriverWait(driver, 10).until(lambda d: d.execute_script("return document.getElementById('frame').complete"))


def test_the_page_shows_phongfits_frames_and_answers_a_slider_and_a_drag(server, browser, tmp_path):
    browser.get(server)
    wait_frames(browser, 1)
    scene = phongfit.default_scene()
    expected = np.round(255 * np.clip(phongfit.render(scene), 0, 1)).astype(np.int16)
    first = shown(browser)
    assert np.abs(first - expected).max() <= 1
    if SHOTS:
        browser.save_screenshot(f"{SHOTS}/lab.png")

    row = browser.find_element(By.CSS_SELECTOR, '[data-path="objects.0.material.shininess"]')
    number = row.find_element(By.CSS_SELECTOR, "input[type=number]")
    number.clear()
    number.send_keys("3\n")  # a broader highlight
    frames = browser.execute_script("return window.lab.frames")
    browser.execute_script("arguments[0].dispatchEvent(new Event('change'))", number)
    wait_frames(browser, frames + 1)
    data = phongfit.scene_to_dict(scene)
    data["objects"][0]["material"]["shininess"] = 3.0
    broader = shown(browser)
    assert np.abs(broader - np.round(255 * np.clip(phongfit.render(data), 0, 1))).max() <= 1
    assert np.abs(broader - first).max() > 10

    frames = browser.execute_script("return window.lab.frames")
    image = browser.find_element(By.ID, "frame")
    ActionChains(browser).move_to_element(image).click_and_hold().move_by_offset(60, 0).release().perform()
    wait_frames(browser, frames + 1)
    turned = shown(browser)
    assert np.abs(turned - broader).max() > 10
    # the state the server reports, as the page's download link gives it, renders to what is shown
    with urllib.request.urlopen(browser.find_element(By.ID, "download").get_attribute("href"), timeout=30) as toml:
        state = tmp_path / "shown.toml"
        state.write_bytes(toml.read())
    assert "shininess = 3.0" in state.read_text()
    assert np.abs(turned - np.round(255 * np.clip(phongfit.render(state), 0, 1))).max() <= 1
    if SHOTS:
        browser.save_screenshot(f"{SHOTS}/lab_turned.png")

    # GL_AMBIENT_AND_DIFFUSE sets both colours, and their controls show it
    both = browser.find_element(By.CSS_SELECTOR, '[data-path="objects.0.material.ambient_and_diffuse"]')
    red = both.find_element(By.CSS_SELECTOR, "input[type=number]")
    red.clear()
    red.send_keys("0.1")
    browser.execute_script("arguments[0].dispatchEvent(new Event('change'))", red)
    for side in ("ambient", "diffuse"):
        box = browser.find_element(By.CSS_SELECTOR, f'[data-path="objects.0.material.{side}"] input[type=number]')
        assert float(box.get_attribute("value")) == 0.1
    errors = [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]
    assert errors == []


@pytest.mark.slow
def test_hidden_change_is_named_by_what_changed_and_recovered_by_the_fit(server, browser):
    browser.get(server)
    wait_frames(browser, 1)
    browser.find_element(By.ID, "reset-view").click()
    wait_frames(browser, 2)
    browser.find_element(By.ID, "hidden").click()
    WebDriverWait(browser, 60).until(lambda d: not d.find_element(By.ID, "target").get_attribute("hidden"))
    browser.find_element(By.ID, "explain").click()
    WebDriverWait(browser, 300).until(lambda d: "explaining" not in d.find_element(By.ID, "explain-out").text)
    assert "gl" in browser.find_element(By.ID, "explain-out").text.lower()
    ticked = browser.execute_script(
        "return [...document.querySelectorAll('input.free:checked')].map((b) => b.dataset.free)"
    )
    assert ticked, browser.find_element(By.ID, "explain-out").text
    browser.find_element(By.ID, "fit").click()
    WebDriverWait(browser, 300).until(lambda d: d.execute_script("return window.lab.fitted !== undefined"))
    fitted = browser.execute_script("return window.lab.fitted")
    hidden = fitted["hidden"]
    assert sorted(ticked) == sorted(hidden["values"])
    for row in fitted["rows"]:  # a value the image cannot tell from another (attenuation's terms) is said so
        if row["determined"]:
            assert np.allclose(row["value"], hidden["values"][row["path"]], rtol=0.02, atol=0.01), row
    assert "step" in browser.find_element(By.ID, "fit-log").text
    if SHOTS:
        browser.save_screenshot(f"{SHOTS}/lab_fit.png")
    assert [e for e in browser.get_log("browser") if e["level"] == "SEVERE"] == []


def test_a_wide_scene_is_shown_in_its_aspect_and_a_slider_steps_naturally(browser):
    """A 128x96 scene is shown 4:3, not stretched to a square; one arrow key moves the
    shininess slider by 1."""
    wide = internals.with_camera(phongfit.default_scene(), {"width": 128, "height": 96})
    url, stop = _serve(wide)
    try:
        browser.get(url)
        wait_frames(browser, 1)
        width, height = browser.execute_script(
            "const r = document.getElementById('frame').getBoundingClientRect(); return [r.width, r.height];"
        )
        assert abs(width / height - 128 / 96) < 0.02, (width, height)
        row = browser.find_element(By.CSS_SELECTOR, '[data-path="objects.0.material.shininess"]')
        slider = row.find_element(By.CSS_SELECTOR, "input[type=range]")
        before = float(slider.get_attribute("value"))
        slider.send_keys(Keys.ARROW_RIGHT)
        assert float(slider.get_attribute("value")) == before + 1
        assert [e for e in browser.get_log("browser") if e["level"] == "SEVERE"] == []
    finally:
        stop()


def test_a_lights_marker_is_dragged_to_move_the_light(browser):
    """The spot over the floor has a marker on the frame; dragging it moves the light (the
    frame changes, and the marker comes back where it was dropped)."""
    scene = phongfit.load_scene(pathlib.Path(__file__).parents[1] / "examples" / "spot_on_floor.toml")
    url, stop = _serve(scene)
    try:
        browser.get(url)
        wait_frames(browser, 1)
        WebDriverWait(browser, 30).until(lambda d: d.find_elements(By.CSS_SELECTOR, ".marker"))
        before, frames = shown(browser), browser.execute_script("return window.lab.frames")
        marker = browser.find_element(By.CSS_SELECTOR, ".marker")
        start = marker.rect
        ActionChains(browser).click_and_hold(marker).move_by_offset(-60, 120).release().perform()
        wait_frames(browser, frames + 1)
        assert np.abs(shown(browser) - before).max() > 10
        moved = browser.find_element(By.CSS_SELECTOR, ".marker").rect
        assert abs(moved["x"] - (start["x"] - 60)) <= 3 and abs(moved["y"] - (start["y"] + 120)) <= 3, (start, moved)
        assert [e for e in browser.get_log("browser") if e["level"] == "SEVERE"] == []
    finally:
        stop()
