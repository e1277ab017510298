"""The four kinds of interactive page in a real, headless Chromium (Debian's /usr/bin/chromium,
driven by playwright), each as the commands write it (the session's runs, conftest.py):
``coulomb run``'s report.html of a reduced-model and of a truth-model run, the reproduction
report (`build_report`, what ``coulomb reproduce`` runs, on 1 h runs) and ``coulomb
campaign-report``'s page of a small campaign. Opened from file:// with the network cut off:
every figure drawn by the page's scripts, a unit on every axis, no JavaScript error, the 3D view
rendered into a WebGL canvas, the slider, play button, legend and run picker working; a
screenshot of each page under the test's tmp_path.

CI (.ci/run) installs Chromium when it is missing; elsewhere, without it (or without playwright)
these tests are skipped, saying why; with CI set they fail instead. One browser serves the
session; each page is opened once per module.
"""

import io
import os
import shutil
from pathlib import Path

import numpy as np
import pytest

from coulomb_formation.reporting import html as h

#: In CI (.ci/run sets up both) a missing browser or driver is a failure, not a skip.
IN_CI = bool(os.environ.get("CI"))
if IN_CI:
    from playwright import sync_api
else:
    sync_api = pytest.importorskip("playwright.sync_api", reason="playwright is not installed")

CHROMIUM = os.environ.get("COULOMB_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
pytestmark = pytest.mark.skipif(
    not IN_CI and not Path(CHROMIUM).is_file(),
    reason=f"Chromium not found at {CHROMIUM} (apt-get install chromium; .ci/run does)",
)
#: Headless, no network services, WebGL through SwiftShader (software) where there is no GPU.
FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
]
#: Axes (of the traces drawn) whose title has no unit in parentheses; a shared axis counts by
#: the one it matches (the JavaScript twin of test_html.axis_problems, on the drawn figures).
AXES_WITHOUT_UNIT = r"""() => { const bad = [], unit = /\([^()]+\)/;
  const text = a => { const t = (a || {}).title; return (t && (t.text ?? t)) || ''; };
  for (const g of document.querySelectorAll('.js-plotly-plot')) {
    const L = g.layout;
    for (const t of g.data) {
      if (t.type === 'scatter3d' || t.type === 'mesh3d') {
        for (const a of ['xaxis', 'yaxis', 'zaxis'])
          if (!unit.test(text(L[t.scene || 'scene'][a]))) bad.push(`${g.id} ${t.name} ${a}`);
        continue;
      }
      for (const l of ['x', 'y']) {
        let axis = L[l + 'axis' + (t[l + 'axis'] || l).slice(1)] || {};
        if (axis.matches) axis = L[l + 'axis' + axis.matches.slice(1)] || {};
        if (!unit.test(text(axis))) bad.push(`${g.id} ${t.name} ${l}axis`);
      }
    }
  }
  return bad; }"""
#: Every figure div has its full layout and its SVG layers: plotly has drawn it.
DRAWN = """() => { const d = [...document.querySelectorAll('.plotly-graph-div')];
  return d.length > 0 && d.every(g => g._fullLayout && g.querySelector('.main-svg')); }"""


@pytest.fixture(scope="session")
def browser():
    with sync_api.sync_playwright() as p:
        # playwright gives every launch a fresh temporary profile (user data dir)
        b = p.chromium.launch(executable_path=CHROMIUM, args=FLAGS, headless=True)
        yield b
        b.close()


@pytest.fixture(scope="module")
def pages(paper_run, truth_cli_run, reproduce_report, campaign_report_run) -> dict[str, Path]:
    """The page of each kind, as the commands wrote it: {kind: path}."""
    assert campaign_report_run[1].exit_code == 0, campaign_report_run[1].output
    return {
        "run-reduced": paper_run[0] / "report.html",
        "run-truth": truth_cli_run[0] / "report.html",
        "reproduce": reproduce_report[0].html,
        "campaign": campaign_report_run[0] / "report.html",
    }


@pytest.fixture(scope="module")
def opened(browser, pages):
    """open(kind): the page of that kind, opened once for this module's tests."""
    cache: dict[str, Opened] = {}

    def open_(kind: str) -> "Opened":
        if kind not in cache:
            cache[kind] = Opened(browser, pages[kind])
        return cache[kind]

    yield open_
    for o in cache.values():
        o.page.close()


class Opened:
    """A page opened from file:// with every request off the file recorded and refused."""

    def __init__(self, browser, path: Path):
        self.errors: list[str] = []
        self.requests: list[str] = []
        self.page = browser.new_page(viewport={"width": 1280, "height": 900})
        self.page.on("console", lambda m: self.errors.append(m.text) if m.type == "error" else None)
        self.page.on("pageerror", lambda e: self.errors.append(f"page error: {e}"))
        self.page.route("**/*", self._route)
        self.page.goto(path.as_uri())
        self.page.wait_for_function(DRAWN, timeout=90_000)

    def _route(self, route):
        if route.request.url.startswith("file:"):
            route.continue_()
        else:
            self.requests.append(route.request.url)
            route.abort()

    def js(self, expression: str, arg=None):
        return self.page.evaluate(expression, arg)


def canvas_colours(opened: Opened, selector: str) -> set[tuple[int, int, int]]:
    """The distinct colours of a screenshot of ``selector`` (PNG decoded with Pillow)."""
    from PIL import Image

    png = opened.page.locator(selector).first.screenshot()
    image = Image.open(io.BytesIO(png)).convert("RGB")
    return {tuple(c) for _, c in image.getcolors(maxcolors=1 << 20)}


def near(colours, hex_colour: str, tol: int = 60) -> bool:
    target = np.array([int(hex_colour[i : i + 2], 16) for i in (1, 3, 5)])
    return any(np.abs(np.array(c) - target).sum() < tol for c in colours)


@pytest.mark.slow
@pytest.mark.parametrize("kind", ["run-reduced", "run-truth", "reproduce", "campaign"])
def test_page_draws_its_figures_offline_without_errors(opened, pages, kind, tmp_path):
    expected = pages[kind].read_text().count("Plotly.newPlot(")
    page = opened(kind)
    plots = page.js("document.querySelectorAll('.js-plotly-plot').length")
    svgs = page.js("document.querySelectorAll('.main-svg').length")
    assert plots == expected >= 2, (plots, expected)
    assert svgs >= 2 * plots
    traces = page.js(
        "[...document.querySelectorAll('.js-plotly-plot')].map(g => g.querySelectorAll("
        "'.scatterlayer .trace, .barlayer .trace, .gl-container canvas').length)"
    )
    assert all(n > 0 for n in traces), traces  # every figure has drawn data
    assert page.js(AXES_WITHOUT_UNIT) == []
    if kind.startswith("run"):
        assert page.js("!!document.querySelector('#fig-1 .gl-container canvas')")
        colours = canvas_colours(page, "#fig-1")
        # the three craft spheres in their colours, on a rendered (not blank) canvas
        assert len(colours) > 50
        assert all(near(colours, c) for c in h.COLORS[:3]), "craft spheres not drawn"
    page.page.screenshot(path=str(tmp_path / f"{kind}.png"), full_page=True)
    assert (tmp_path / f"{kind}.png").stat().st_size > 10_000
    assert not page.errors, page.errors
    assert not page.requests, page.requests  # self-contained: nothing fetched


@pytest.mark.slow
def test_slider_and_play_move_the_formation(opened, truth_cli_run):
    truth = truth_cli_run[1]
    page = opened("run-truth")
    gd = "document.getElementById('fig-1')"
    centres = page.js(f"{gd}.data.findIndex(t => t.name === 'craft centres')")
    n_frames = page.js(f"{gd}._transitionData._frames.length")
    assert centres > 0 and n_frames == min(h.FRAMES, truth.sizes["time"])
    assert page.js(f"{gd}._fullLayout.sliders[0].active") == 0  # no autoplay
    # the slider's last step: the craft centres move to the run's last positions
    page.js(
        f"""() => {{ const g = {gd}; const s = g.layout.sliders[0].steps;
        return Plotly.animate(g, s[s.length - 1].args[0], s[s.length - 1].args[1]); }}"""
    )
    xyz = page.js(  # _fullData: the decoded (base64 -> typed array) coordinates
        f"['x','y','z'].map(a => Array.from({gd}._fullData.find("
        "t => t.name === 'craft centres')[a]))"
    )
    np.testing.assert_allclose(np.array(xyz).T, truth["position"].values[-1], atol=1e-4 * 40)
    # play from the start: the slider advances by itself
    page.js(f"() => Plotly.animate({gd}, ['f0'], {{frame: {{duration: 0}}}})")
    page.page.locator("#fig-1 .updatemenu-button").first.click()
    page.page.wait_for_function(f"{gd}._fullLayout.sliders[0].active >= 3", timeout=30_000)
    page.page.locator("#fig-1 .updatemenu-button").nth(1).click()  # pause
    page.page.wait_for_function(f"!{gd}._transitionData._animationRaf")
    paused_at = page.js(f"{gd}._fullLayout.sliders[0].active")
    page.page.wait_for_timeout(500)
    assert page.js(f"{gd}._fullLayout.sliders[0].active") == paused_at < n_frames - 1
    assert not page.errors, page.errors


@pytest.mark.slow
def test_legend_toggles_a_controller_in_every_panel(opened):
    """The reproduction report's keeping comparison: clicking smc-realizable in the legend hides
    it in the four panels and leaves the other two controllers shown."""
    page = opened("reproduce")
    fig = page.js(
        """[...document.querySelectorAll('.js-plotly-plot')].findIndex(
             g => g.data.some(t => t.legendgroup === 'smc-realizable'))"""
    )
    assert fig >= 0
    gd = f"document.querySelectorAll('.js-plotly-plot')[{fig}]"
    group = f"{gd}.data.filter(t => t.legendgroup === 'smc-realizable')"
    assert page.js(f"{group}.length") == 4  # theta, psi, l12, l23
    assert page.js(f"{gd}.data.filter(t => t.showlegend !== false).map(t => t.legendgroup)") == [
        "paper-smc",
        "smc-realizable",
        "formation-keeping",
    ]
    item = page.page.locator(f"#{page.js(gd + '.id')} .legend .traces").nth(1)
    item.click()
    page.page.wait_for_function(f"{group}.every(t => t.visible === 'legendonly')")
    for other in ("paper-smc", "formation-keeping"):
        shown = page.js(f"{gd}.data.filter(t => t.legendgroup === '{other}')")
        assert len(shown) == 4 and all(t.get("visible", True) is True for t in shown)
    assert not page.errors, page.errors


@pytest.mark.slow
def test_run_picker_shows_the_chosen_run(opened):
    page = opened("campaign")
    fig = page.js(
        "[...document.querySelectorAll('.js-plotly-plot')].findIndex(g => "
        "(g.layout.updatemenus || []).length && g.layout.updatemenus[0].buttons.length > 1)"
    )
    assert fig >= 0
    gd = f"document.querySelectorAll('.js-plotly-plot')[{fig}]"
    div = page.js(gd + ".id")
    labels = page.js(f"{gd}.layout.updatemenus[0].buttons.map(b => b.label)")
    page.page.locator(f"#{div} .updatemenu-header-group").click()
    page.page.locator(f"#{div} .updatemenu-dropdown-button").nth(2).click()
    page.page.wait_for_function(f"{gd}._fullLayout.updatemenus[0].active === 2")
    shown = page.js(f"{gd}.data.filter(t => t.visible === true).map(t => t.name)")
    assert shown and set(shown) == {labels[2]}
    assert not page.errors, page.errors


@pytest.mark.slow
def test_errors_and_requests_are_caught(browser, pages):
    """The checks above can fail: a thrown error, a rejected promise with a reason, a console
    error and a request off the file are all recorded (only plotly's reasonless rejections of
    interrupted animations are marked handled by the page)."""
    page = Opened(browser, pages["reproduce"])
    try:
        page.js("() => { setTimeout(() => { throw new Error('thrown'); }); }")
        page.js("() => { Promise.reject(new Error('rejected')); }")
        page.js("() => { Promise.reject(); }")  # what plotly does on an interrupted animation
        page.js("() => console.error('logged')")
        page.js("() => fetch('https://example.invalid/x').catch(() => null)")
        page.page.wait_for_timeout(300)
        text = " ".join(page.errors)
        assert "thrown" in text and "rejected" in text and "logged" in text
        assert "Failed to load resource" in text  # the refused request, logged by Chromium
        assert len(page.errors) == 4 and "page error: undefined" not in page.errors
        assert page.requests == ["https://example.invalid/x"]
    finally:
        page.page.close()
