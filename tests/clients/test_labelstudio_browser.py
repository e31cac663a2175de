"""Label Studio's labelling view, in a real browser, shows what a push put there: the frame
and its predicted masks. Debian's chromium, headless, driven by Playwright from pip
(`scripts/setup.sh --test` installs both; Playwright's own browser download is never used).

Label Studio's editor fetches each image with `crossorigin="anonymous"`, by XHR into a blob:
an image server without CORS headers leaves the editor blank, with "blocked by CORS policy" in
the console. It draws each brush region on a Konva layer of its own, whose id is the region's.
"""

from __future__ import annotations

import shutil
from pathlib import Path
from typing import Any

import pytest
from playwright.sync_api import Page, sync_playwright

from clients import Client
from clients.labelstudio import label_config, push

from ..server.exports.conftest import build_mask
from .conftest import Segmented
from .labelstudio_server import LabelStudioServer, unavailable
from .test_labelstudio import arm_labels

CHROMIUM_ARGS = [
    "--no-sandbox",  # the tests run as root
    "--headless",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]
EDITOR_WAIT_MS = 90_000  # the editor is up in about 15 s here, longer on a busy machine

# The editor's image once it has loaded (its naturalWidth), or the editor's error saying it cannot.
EDITOR_IMAGE = """() => {
  const image = document.querySelector('.lsf-image img');
  if (image && image.complete && image.naturalWidth > 0) return {width: image.naturalWidth};
  const text = document.body.innerText, at = text.indexOf('There was an issue loading URL');
  return at >= 0 ? {error: text.slice(at, at + 400)} : null;
}"""
# The pixels painted on the Konva layer of brush region `id` (alpha > 0), and the layer's size.
BRUSH_PIXELS = """(id) => {
  for (const stage of (window.Konva ? window.Konva.stages : [])) {
    for (const layer of stage.getLayers()) {
      if (layer.id() !== id) continue;
      const canvas = layer.getNativeCanvasElement();
      const pixels = canvas.getContext('2d').getImageData(0, 0, canvas.width, canvas.height).data;
      let painted = 0;
      for (let k = 3; k < pixels.length; k += 4) if (pixels[k] > 0) painted++;
      if (painted) return {painted, width: canvas.width, height: canvas.height};
    }
  }
  return null;
}"""


@pytest.mark.slow
@pytest.mark.browser
def test_the_labelling_view_shows_the_frame_and_its_predicted_masks(
    labelstudio: LabelStudioServer,
    segmented: Segmented,
    segmented_client: Client,
    description: dict[str, Any],
    tmp_path: Path,
) -> None:
    chromium = shutil.which("chromium")
    if chromium is None:
        unavailable("Debian's chromium is not installed: run `scripts/setup.sh --test`")
    project = labelstudio.create_project(label_config(arm_labels(description)))
    push(
        segmented_client,
        segmented.surgery_id,
        ls_url=labelstudio.url,
        ls_token=labelstudio.pat,
        project=project,
        frames=[1],
    )
    (task,) = labelstudio.tasks(project)
    ((region,),) = (p["result"] for p in labelstudio.predictions(task["id"]))
    width, height = region["original_width"], region["original_height"]
    console: list[str] = []
    with sync_playwright() as playwright:
        browser = playwright.chromium.launch(executable_path=chromium, args=CHROMIUM_ARGS)
        try:
            page = browser.new_page(viewport={"width": 1400, "height": 900})
            page.on("console", lambda message: console.append(message.text))
            page.on("pageerror", lambda error: console.append(str(error)))
            try:
                log_in(page, labelstudio)
                page.goto(f"{labelstudio.url}/projects/{project}/data?task={task['id']}")
                shown = page.wait_for_function(EDITOR_IMAGE, timeout=EDITOR_WAIT_MS).json_value()
                assert shown == {"width": width}, (shown, [m for m in console if "CORS" in m])
                brush = page.wait_for_function(BRUSH_PIXELS, arg=region["id"], timeout=EDITOR_WAIT_MS).json_value()
            except Exception:
                page.screenshot(path=tmp_path / "labelstudio.png")
                raise
        finally:
            browser.close()
    assert [m for m in console if "CORS" in m] == []
    # The whole mask is drawn, not a speck: the painted share of the layer is the mask's share of the frame.
    share = brush["painted"] / (brush["width"] * brush["height"])
    expected = float(build_mask(1, height, width).mean())
    assert abs(share - expected) < 0.15 * expected, (share, expected)


def log_in(page: Page, labelstudio: LabelStudioServer) -> None:
    page.goto(f"{labelstudio.url}/user/login")
    page.fill("input[name=email]", labelstudio.username)
    page.fill("input[name=password]", labelstudio.password)
    page.click("button[type=submit]")
    page.wait_for_url(lambda url: "/user/login" not in url)
