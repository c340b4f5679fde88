"""The HTML viewer (ggconv.view and ``ggconv view``): a self-contained page, and in headless
Chromium (Debian's chromium + chromium-driver; skipped with a reason where absent) it runs
without JavaScript errors and shows the mesh."""

from __future__ import annotations

import io
import json
import os
import re
import shutil
import tempfile
import time

import numpy as np
import pytest

from ggconv.cli import main
from ggconv.errors import GGConvError
from ggconv.mesh import make_blob, make_sphere
from ggconv.view import write_view_html

CHROMIUM = next((p for p in ("/usr/bin/chromium", "/usr/bin/chromium-browser") if os.path.exists(p)), None)
CHROMEDRIVER = shutil.which("chromedriver") or (
    "/usr/bin/chromedriver" if os.path.exists("/usr/bin/chromedriver") else None
)


def _assert_self_contained(page: str) -> None:
    assert len(page) > 1_000_000  # plotly.js is inlined
    assert not re.search(r"<script[^>]+src=", page)  # no external script
    assert "<link" not in page and "<iframe" not in page
    # (plotly.js itself mentions URLs, e.g. map tiles; a Mesh3d page never fetches them)


def test_write_view_html_self_contained(tmp_path):
    mesh = make_sphere(2)
    path = write_view_html(
        tmp_path / "page.html", mesh, {"height": mesh.vertices[:, 2], "pair": mesh.vertices[:, :2]}
    )
    page = path.read_text(encoding="utf-8")
    _assert_self_contained(page)
    for label in ("height", "pair[0]", "pair[1]"):
        assert f'"label":"{label}"' in page
    with pytest.raises(GGConvError, match="values"):
        write_view_html(tmp_path / "bad.html", mesh, {"short": np.zeros(5)})


def test_view_of_an_output_folder(tmp_path, capsys):
    mesh = make_blob(2)
    folder = tmp_path / "eigen-blob"
    folder.mkdir()
    mesh.write(folder / "eigenfunctions.ply", {"phi": mesh.vertices[:, :2]})
    mesh.write(folder / "reconstruction.obj")
    assert main(["view", str(folder)]) == 0
    page = (folder / "view.html").read_text(encoding="utf-8")
    _assert_self_contained(page)
    for label in ("eigenfunctions.ply: phi_0", "eigenfunctions.ply: phi_1", "reconstruction.obj"):
        assert f'"label":"{label}"' in page
    # A mesh file: x, y, z coordinates as fields, page in the current folder by default.
    out = tmp_path / "sphere.html"
    assert main(["view", "builtin:sphere", "--out", str(out)]) == 0
    assert '"label":"z"' in out.read_text(encoding="utf-8")
    capsys.readouterr()
    empty = tmp_path / "empty"
    empty.mkdir()
    assert main(["view", str(empty)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("error:")


def test_view_refuses_bad_output_name(tmp_path, capsys):
    assert main(["view", "builtin:sphere", "--out", str(tmp_path / "page.png")]) == 2
    assert capsys.readouterr().err.startswith("error:")


def _browser():
    if CHROMIUM is None or CHROMEDRIVER is None:
        pytest.skip(
            "headless Chromium not installed "
            "(Debian packages chromium and chromium-driver; .ci/run installs them)"
        )
    webdriver = pytest.importorskip(
        "selenium.webdriver", reason="selenium is not installed (pip install -e '.[test]')"
    )
    from selenium.webdriver.chrome.service import Service

    options = webdriver.ChromeOptions()
    options.binary_location = CHROMIUM
    profile = tempfile.mkdtemp(prefix="ggconv-chromium-")
    for flag in (
        "--headless=new",
        "--no-sandbox",
        "--use-angle=swiftshader",
        "--enable-unsafe-swiftshader",
        "--disable-dev-shm-usage",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--no-first-run",
        "--window-size=800,600",
        f"--user-data-dir={profile}",
    ):
        options.add_argument(flag)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    try:
        driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=options)
    except Exception as exc:  # a broken install: say so rather than fail on the browser itself
        shutil.rmtree(profile, ignore_errors=True)
        pytest.skip(f"headless Chromium did not start: {str(exc).splitlines()[0][:200]}")
    return driver, profile


def test_page_in_headless_chromium(tmp_path):
    from PIL import Image

    mesh = make_blob(3)
    path = write_view_html(tmp_path / "blob.html", mesh, {"x": mesh.vertices[:, 0], "z": mesh.vertices[:, 2]})
    driver, profile = _browser()
    try:
        driver.get(path.resolve().as_uri())
        deadline = time.time() + 30
        while time.time() < deadline:
            ready = driver.execute_script(
                "var g = document.querySelector('.js-plotly-plot');"
                "return !!(g && g._fullLayout && g.querySelector('canvas'));"
            )
            if ready:
                break
            time.sleep(0.1)
        assert ready, "the plot never appeared"
        # Choose the second field from the list, as a user would (the button's own restyle).
        driver.execute_script(
            "var g = document.querySelector('.js-plotly-plot');"
            "var b = g.layout.updatemenus[0].buttons[1]; return Plotly.restyle(g, b.args[0]);"
        )
        time.sleep(1.5)  # let the WebGL scene draw
        chosen = driver.execute_script(
            "var g = document.querySelector('.js-plotly-plot');"
            "return [g.data[0].cmax, g.data[0].intensity.length];"
        )
        assert chosen[1] == mesh.n_vertices
        assert abs(chosen[0] - np.abs(mesh.vertices[:, 2]).max()) < 1e-4
        logs = driver.get_log("browser")
        png = driver.get_screenshot_as_png()
    finally:
        driver.quit()
        shutil.rmtree(profile, ignore_errors=True)
    severe = [entry for entry in logs if entry.get("level") == "SEVERE"]
    assert not severe, json.dumps(severe, indent=1)[:2000]
    shot = np.asarray(Image.open(io.BytesIO(png)).convert("RGB")).astype(int)
    h, w = shot.shape[:2]
    centre = shot[h // 4 : 3 * h // 4, w // 4 : 3 * w // 4]
    not_background = (np.abs(centre - 255).sum(axis=2) > 30).mean()
    assert not_background > 0.1, f"the screenshot's centre is blank ({not_background:.3f} non-white)"
    # The mesh is coloured (the field), not only gray.
    assert (np.abs(centre[..., 0] - centre[..., 2]) > 60).mean() > 0.02
