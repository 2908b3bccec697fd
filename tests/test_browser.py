"""The slider panels in a real browser: JupyterLab from .venv, driven by headless Chromium.

For each chapter notebook, JupyterLab opens a copy that keeps the parameters, the set-up and the
slider cells (the rest of each notebook runs under nbval), runs it, checks that the panel renders
(no "Error displaying widget", no traceback), then moves every enabled slider through its editable
readout and checks that the plot image changes, and that a disabled slider shows its reason.

The time from committing a value (Enter) to the new image being decoded in the page is measured for
every move and written, with a screenshot per move, to ``REGEN_BROWSER_ARTIFACTS`` (default: the
test's temporary folder). It is reported, not asserted: ``make bench`` measures performance.

Uses Debian's /usr/bin/chromium through Playwright (never a downloaded browser). Skipped on a
developer machine without Chromium; under CI (CI=true) a missing browser is a failure, not a skip.
"""
import json
import os
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import nbformat
import pytest

from regen_suspension.workflow import batch

CHROMIUM = "/usr/bin/chromium"
ROOT = Path(__file__).resolve().parents[1]
TOKEN = "regen-suspension-browser-test"

if not Path(CHROMIUM).exists():
    if os.environ.get("CI"):
        raise RuntimeError(f"{CHROMIUM} is missing: .ci/run must install it (apt-get install -y chromium)")
    pytest.skip(f"{CHROMIUM} not installed (apt-get install chromium); CI installs it", allow_module_level=True)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _panel_copy(name: str, folder: Path) -> str:
    """The notebook with only its parameters, set-up and slider cells (from the '## Sliders' heading on)."""
    nb = nbformat.read(str(ROOT / "notebooks" / f"{name}.ipynb"), as_version=4)
    start = next(i for i, c in enumerate(nb.cells) if c.cell_type == "markdown" and c.source.startswith("## Sliders"))
    params = next(i for i, c in enumerate(nb.cells) if "parameters" in c.metadata.get("tags", []))
    nb.cells = nb.cells[:params + 2] + nb.cells[start:]
    for c in nb.cells:
        if c.cell_type == "code":
            c.outputs, c.execution_count = [], None
    nbformat.write(nb, str(folder / f"{name}.ipynb"))
    return f"{name}.ipynb"


@pytest.fixture(scope="module")
def lab(tmp_path_factory):
    """JupyterLab on copies of the notebooks (the browser's autosave must not touch the repository)."""
    work = tmp_path_factory.mktemp("lab")
    for name in batch.CHAPTERS:
        _panel_copy(name, work)
    port = _free_port()
    jupyter = Path(sys.executable).parent / "jupyter"
    proc = subprocess.Popen(
        [str(jupyter), "lab", "--no-browser", "--ip=127.0.0.1", f"--port={port}", f"--IdentityProvider.token={TOKEN}", "--allow-root",
         f"--ServerApp.root_dir={work}", "--ServerApp.disable_check_xsrf=True", "--LabApp.news_url=None",
         "--LabApp.check_for_updates_class=jupyterlab.NeverCheckForUpdate"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=dict(os.environ))
    url = f"http://127.0.0.1:{port}"
    deadline = time.time() + 60
    while time.time() < deadline:
        if proc.poll() is not None:
            raise RuntimeError("JupyterLab exited:\n" + proc.stdout.read().decode(errors="replace"))
        try:
            urllib.request.urlopen(f"{url}/api/status?token={TOKEN}", timeout=2)
            break
        except OSError:
            time.sleep(0.5)
    else:
        proc.kill()
        raise RuntimeError("JupyterLab did not start within 60 s:\n" + proc.stdout.read().decode(errors="replace"))
    yield url
    proc.terminate()
    try:
        proc.wait(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(
            executable_path=CHROMIUM, headless=True,
            args=["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync"])  # launch() uses a fresh temporary profile
        yield b
        b.close()


@pytest.fixture(scope="module")
def artifacts(tmp_path_factory):
    d = Path(os.environ.get("REGEN_BROWSER_ARTIFACTS") or tmp_path_factory.mktemp("browser"))
    d.mkdir(parents=True, exist_ok=True)
    return d


def _accept_dialogs(page):
    """Accept any modal dialog, as a user would (e.g. 'Select Kernel' with Python 3 preselected)."""
    for _ in range(5):
        dialog = page.locator(".jp-Dialog")
        if not dialog.count():
            return
        dialog.first.locator(".jp-mod-accept").first.click()
        page.wait_for_timeout(500)


def _run_all_cells(page, attempts: int = 3):
    """Run > Run All Cells, and check that execution really started (first code cell gets a count).

    On a first launch the click can land before the notebook panel has focus and be lost; it is
    retried, and the test fails with that message if execution never starts.
    """
    no_news = page.get_by_role("button", name="No", exact=True)  # the news notification's "No"
    if no_news.count():
        no_news.first.click()
    for _ in range(attempts):
        _accept_dialogs(page)
        page.wait_for_selector(".jp-Notebook-ExecutionIndicator[data-status='idle']", timeout=90_000)
        page.locator(".jp-Notebook .jp-Cell").first.click()
        page.locator(".lm-MenuBar-itemLabel", has_text="Run").first.click()
        page.locator(".lm-Menu-itemLabel", has_text="Run All Cells").first.click()
        try:
            page.wait_for_function(
                "() => [...document.querySelectorAll('.jp-CodeCell .jp-InputPrompt')]"
                ".some(p => /\\[(\\d+|\\*)\\]/.test(p.textContent))", timeout=30_000)
            return
        except Exception:
            continue
    raise AssertionError(f"'Run All Cells' did not start execution after {attempts} attempts")


# resolves with the time (ms, page clock) at which the panel's status line reports the new update and
# every image of the panel whose src changed has been decoded: the plot is drawn
WATCH = """([oldStatus, oldSrcs]) => new Promise(resolve => {
  const check = () => {
    const status = document.querySelector('.regen-panel-status');
    if (!status || status.innerText === oldStatus) return false;
    const imgs = [...document.querySelectorAll('.widget-image')];
    Promise.all(imgs.filter((im, k) => im.getAttribute('src') !== oldSrcs[k]).map(im => im.decode()))
      .then(() => resolve(performance.now()));
    return true;
  };
  if (check()) return;
  const obs = new MutationObserver(() => { if (check()) obs.disconnect(); });
  obs.observe(document.body, {subtree: true, childList: true, characterData: true, attributes: true});
})"""


def _far(slider) -> str:
    lo, hi, val = (float(slider.get_attribute(a) or "nan") for a in ("aria-valuemin", "aria-valuemax", "aria-valuenow"))
    return f"{lo if abs(val - lo) > abs(val - hi) else hi:g}"


@pytest.mark.parametrize("name", batch.CHAPTERS)
def test_every_slider_moves_the_plot_in_the_browser(lab, browser, artifacts, name):
    page = browser.new_page(viewport={"width": 1400, "height": 1100})
    timings = []
    try:
        page.set_default_timeout(60_000)
        # a workspace of its own: JupyterLab would otherwise reopen the previous test's notebook beside it
        page.goto(f"{lab}/lab/workspaces/{name}/tree/{name}.ipynb?reset&token={TOKEN}")
        page.wait_for_selector(".jp-Notebook .jp-Cell", timeout=90_000)
        page.wait_for_timeout(2000)  # JupyterLab may open 'Select Kernel' once the session starts
        _run_all_cells(page)
        imgs = page.locator(".widget-image")
        img = imgs.first
        img.wait_for(state="visible", timeout=240_000)
        page.wait_for_selector(".jp-Notebook-ExecutionIndicator[data-status='idle']", timeout=240_000)
        img.scroll_into_view_if_needed()
        page.screenshot(path=str(artifacts / f"{name}_first.png"))
        assert page.get_by_text("Error displaying widget").count() == 0
        errors = page.locator(".jp-OutputArea-output[data-mime-type='application/vnd.jupyter.stderr']")
        tracebacks = [t for t in errors.all_inner_texts() if "Traceback" in t or "Error" in t]
        assert not tracebacks, tracebacks
        sliders = page.locator(".widget-slider")
        assert sliders.count() >= 4  # speed, Re, B, road factor
        moved = 0
        for k in range(sliders.count()):
            s = sliders.nth(k)
            label = s.locator(".widget-label").first.inner_text().strip()
            handle = s.locator("[role='slider']").first
            readout = s.locator(".widget-readout")
            if readout.get_attribute("contenteditable") != "true":  # a disabled slider: its reason stands beside it
                note = s.locator("xpath=..").inner_text()
                assert len(note.strip()) > len(label) + 20, f"{label}: disabled without a reason"
                timings.append({"notebook": name, "slider": label, "disabled": True})
                continue
            value = _far(handle)
            before = [imgs.nth(j).get_attribute("src") for j in range(imgs.count())]
            old_status = page.locator(".regen-panel-status").first.inner_text()
            readout.click()
            page.keyboard.press("Control+A")
            page.keyboard.type(value)
            t0 = page.evaluate("() => performance.now()")
            page.keyboard.press("Enter")
            t1 = page.evaluate(WATCH, [old_status, before])
            after = [imgs.nth(j).get_attribute("src") for j in range(imgs.count())]
            assert after != before, f"{label}: the plot did not change"
            status = page.locator(".regen-panel-status").first.inner_text()
            kernel = float(status.rsplit("updated in ", 1)[1].split(" s")[0]) if "updated in " in status else None
            timings.append({"notebook": name, "slider": label, "value": value, "update_s": (t1 - t0) / 1000.0,
                            "kernel_s": kernel})
            img.scroll_into_view_if_needed()
            page.screenshot(path=str(artifacts / f"{name}_{k}_{label.split(' ')[0]}.png"))
            moved += 1
        assert moved >= 3
        assert page.get_by_text("Error displaying widget").count() == 0
    except Exception as exc:
        shot = artifacts / f"{name}_failure.png"
        page.screenshot(path=str(shot), full_page=True)
        dialogs = page.locator(".jp-Dialog").all_inner_texts()
        raise AssertionError(f"{exc}\nscreenshot: {shot}\ndialogs: {dialogs}") from exc
    finally:
        with open(artifacts / "browser_updates.json", "a") as fh:
            for t in timings:
                fh.write(json.dumps(t) + "\n")
        page.close()
