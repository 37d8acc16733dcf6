"""The live view: a web page served by the running simulated cell, loaded in a real browser
(Debian's chromium, headless, through selenium): the clay and the executed grasps are drawn
(pixels of their colours) and the episode's CD per grasp is on the page."""
import shutil
import socket
import time

import numpy as np
import pytest

from helpers.cell_graph import launch_graph, sculpt, wait_cameras_live
from helpers.ros_harness import REPO, node_command

pytestmark = pytest.mark.ros


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def browser():
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service
    assert shutil.which("chromedriver"), "tools/setup.sh installs chromium and chromium-driver"
    options = Options()
    for arg in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage",
                "--window-size=1000,700", "--use-angle=swiftshader",
                "--enable-unsafe-swiftshader"):
        options.add_argument(arg)
    return webdriver.Chrome(options=options, service=Service(shutil.which("chromedriver")))


def colour_counts(png: bytes) -> dict:
    import io

    from PIL import Image
    im = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    r, g, b = im[..., 0], im[..., 1], im[..., 2]
    return {"clay": int(((g > r + 40) & (g > b + 40)).sum()),          # green clay
            "executed": int(((r > 150) & (b > 120) & (g < 90)).sum())}   # magenta grasps


def test_the_page_of_the_running_cell_draws_the_clay_and_the_grasps(launch, ros_client):
    port = free_port()
    launch_graph(launch, ["-p", "camera_rate:=2.0"])
    launch(node_command("cell_frames", params=REPO / "config" / "cell_frames.yaml"),
           name="cell_frames")
    launch(node_command("live_view", ros_args=["-p", "host:=127.0.0.1", "-p", f"port:={port}"]),
           name="live_view")
    wait_cameras_live(ros_client)
    driver = browser()
    try:
        driver.get(f"http://127.0.0.1:{port}")
        time.sleep(3)
        before = colour_counts(driver.get_screenshot_as_png())
        result, _ = sculpt(ros_client, "x", 2)
        assert result.success, result.message
        deadline, seen = time.monotonic() + 60, before
        while time.monotonic() < deadline:
            seen = colour_counts(driver.get_screenshot_as_png())
            text = driver.find_element("tag name", "body").text
            if seen["clay"] > 500 and seen["executed"] > 50 and "2: " in text:
                break
            time.sleep(1)
        assert seen["clay"] > 500 and seen["executed"] > 50, (before, seen)
        assert before["executed"] == 0, before            # nothing executed before the episode
        assert "CD to the goal after each grasp: 1: " in text and "2: " in text, text
    finally:
        driver.quit()


def test_the_scene_keeps_one_episode_curve_and_replaces_grasps():
    from sculpt_bringup.live_view import LiveScene
    from sculpt_core.cell_config import load_cell
    cell = load_cell()
    scene = LiveScene(cell, "127.0.0.1", free_port())
    try:
        scene.grasps("executed", [[0.6, 0.0, 0.13, 0.3, 0.03]] * 3)
        scene.grasps("executed", [[0.6, 0.0, 0.13, 0.3, 0.03]])
        for k, cd in ((1, 0.012), (2, 0.010), (3, 0.009)):
            scene.chamfer(k, cd)
        assert scene.drawn()["/executed"] == 1 and scene.drawn()["/cd_curve"] == 3
        scene.chamfer(1, 0.013)                      # a new episode starts a new curve
        assert scene.drawn()["/cd_curve"] == 1 and "13.0 mm" in scene.status.content
        for cam in cell.cameras:
            scene.camera(cam.name, cam.base_from_camera)
        assert sum(k.startswith("/cameras/") for k in scene.drawn()) == 4
    finally:
        scene.close()
