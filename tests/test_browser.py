"""End to end in a real front end: what a student sees in JupyterLab, and what a feedback page runs.

1. The student kit (`python -m grader student-kit`), unzipped into a folder with the solution saved
   as its `lab3.ipynb`, opened in JupyterLab and run with Run > Run All Cells in headless Chromium,
   as a student would (full mode: no LAB_GRADING). Then, in the page: every code cell ran; every
   video plays (its source decodes: `duration` > 0, `readyState` 4, frames of a positive size, and
   its playback advances); every `check("Q..")` cell shows all its public tests passing; every
   figure is a decoded PNG image. No cell shows an error: JupyterLab draws a traceback with the
   same mime type as stderr, so errors are read from the notebook saved with File > Save Notebook.
   The kernel is the venv's Python, and the self-check it ran is the kit's own `grader/`. One
   written answer is just "Yes.": `check("answers")` counts it and flags it as too short. The
   past-termination video, paused where its predicted cart is out of view, shows the cart held at
   the screen's edge beside a red bar, and its cell says from which step.
2. A feedback page (`python -m grader grade NB --html`) of a submission whose written answer, whose
   function's return value and whose error message hold `<script>` and `<img onerror>`: opened in
   Chromium, none of it runs, and the text is shown escaped, for the student to read.

Cells are found by what their code calls (`show_video(`, `check(`, `plt.show()` or a function that
calls it), never by what they print, so the notebook may change its numbers freely.

Screenshots (the video cells' videos, the check cells, the figures, the whole window at the end, the
feedback page) and JupyterLab's log go to $BROWSER_ARTIFACTS, else tests/artifacts/browser/
(ignored by git); CI keeps them as artefacts. Warnings a student would see in red (stderr) are
written to stderr.txt there and raised as pytest warnings.

These tests need Chromium, chromedriver, Selenium and JupyterLab. Without them they are skipped
locally, saying how to install them, and fail in CI (CI installs them: .ci/run).
"""

from __future__ import annotations

import ast
import json
import os
import re
import subprocess
import sys
import time
import warnings
import zipfile
from pathlib import Path

import nbformat
import numpy as np
import pytest
from browser import INSTALL_HINT, JupyterLab, artifacts_dir, browser_problem, chromium
from lab3 import DEFAULT_SOLUTION, LAB, NOTEBOOK_NAME, QUESTIONS, REPO_ROOT
from needs import skip_unless_available

pytestmark = [
    pytest.mark.browser,
    *skip_unless_available(browser_problem(), "run the browser tests", INSTALL_HINT),
]

NOTEBOOK_OPEN_TIMEOUT = 180.0  # the page, its cells and an idle kernel
RUN_ALL_TIMEOUT = 600.0  # the solution takes 35-120 s in full mode; the machine may be busy
VIDEO_TIMEOUT_MS = 60_000  # per cell, for its videos to load and play
ATTACK = "<script>window.__pwned=1</script><img src=x onerror=window.__pwned=2>"
SHORT_ANSWER = "Q5.p_random"  # answered "Yes." in the kit's notebook: check("answers") flags it
PAST_END_VIDEO = "past_termination"  # its predicted cart leaves the screen from about step 70
PAST_END_STEP = 80  # a step where it is out of view: the frame must show it held at the edge

# --- the notebook, as code -----------------------------------------------------------------------


def _calls(node: ast.AST, into: list[ast.Call], top: bool) -> list[ast.Call]:
    """The calls in `node`; with `top`, only those that run when the cell runs (not inside a def,
    a class or a lambda)."""
    if top and isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef, ast.Lambda)):
        return into
    if isinstance(node, ast.Call):
        into.append(node)
    for child in ast.iter_child_nodes(node):
        _calls(child, into, top)
    return into


def _parse(source: str) -> ast.Module:
    # IPython's `!cmd` and `%magic` lines are not Python; blank them out for the parse.
    return ast.parse(re.sub(r"(?m)^\s*[!%].*$", "", source))


def _name(call: ast.Call) -> str:
    return ast.unparse(call.func)


class Plan:
    """What each code cell of the notebook should show, from its code: cell index -> ..."""

    def __init__(self, nb: nbformat.NotebookNode) -> None:
        self.nb = nb
        self.kinds = [cell.cell_type for cell in nb.cells]
        self.code = [i for i, cell in enumerate(nb.cells) if cell.cell_type == "code"]
        trees = {i: _parse(nb.cells[i].source) for i in self.code}
        # the functions that draw a figure: plt.show() in their body
        plotting = {"plt.show"}
        for tree in trees.values():
            for node in ast.walk(tree):
                if isinstance(node, ast.FunctionDef) and any(
                    _name(c) == "plt.show" for c in _calls(node, [], top=False)
                ):
                    plotting.add(node.name)
        self.videos: dict[int, int] = {}  # cell -> how many show_video calls it makes
        self.video_names: dict[str, int] = {}  # a video's folder -> the cell that shows it
        self.checks: dict[int, list[str]] = {}  # cell -> the questions it checks
        self.figures: dict[int, int] = {}  # cell -> how many figures it draws
        for i, tree in trees.items():
            calls = _calls(tree, [], top=True)
            if n := sum(_name(c) == "show_video" for c in calls):
                self.videos[i] = n
            for c in calls:
                if _name(c) == "show_video" and c.args and isinstance(c.args[0], ast.Constant):
                    self.video_names[c.args[0].value] = i
            if n := sum(_name(c) in plotting for c in calls):
                self.figures[i] = n
            asked = [
                c.args[0].value
                for c in calls
                if _name(c) == "check" and c.args and isinstance(c.args[0], ast.Constant)
            ]
            if asked:
                self.checks[i] = asked

    def label(self, index: int) -> str:
        """How the report names a cell: its number counted from 1, as in the grader's reports,
        and its id."""
        return f"cell {index + 1} ({self.nb.cells[index].get('id', 'no id')})"


# --- the page ------------------------------------------------------------------------------------

CELLS_JS = "return document.querySelectorAll('.jp-Notebook .jp-Cell')"
STATUS_JS = (
    "const e = document.querySelector('.jp-Notebook-ExecutionIndicator');"
    "return e ? e.getAttribute('data-status') : null"
)
PROMPTS_JS = """
return [...document.querySelectorAll('.jp-Notebook .jp-Cell')].map(cell => {
  const prompt = cell.querySelector('.jp-InputArea-prompt');
  return prompt ? prompt.textContent.trim() : null;
});
"""
OUTPUTS_JS = """
const cell = document.querySelectorAll('.jp-Notebook .jp-Cell')[arguments[0]];
return [...cell.querySelectorAll('.jp-OutputArea-output')].map(o => ({
  mime: o.getAttribute('data-mime-type'), text: o.innerText}));
"""
DIALOGS_JS = "return [...document.querySelectorAll('.jp-Dialog')].map(d => d.innerText)"
# Resolves with the state of each video in a cell once each has loaded and played, or errs, or
# after the timeout: then the last state seen says what was missing.
VIDEOS_JS = """
const [index, timeoutMs, done] = arguments;
const cell = document.querySelectorAll('.jp-Notebook .jp-Cell')[index];
cell.scrollIntoView({block: 'center'});
const videos = [...cell.querySelectorAll('.jp-OutputArea-output video')];
const start = performance.now();
const state = v => {
  let played = 0;
  for (let i = 0; i < v.played.length; i++) played += v.played.end(i) - v.played.start(i);
  return {readyState: v.readyState, duration: v.duration, width: v.videoWidth,
          height: v.videoHeight, played: played, paused: v.paused,
          error: v.error ? `${v.error.code} ${v.error.message}` : null,
          type: (v.querySelector('source') || v).getAttribute('type'),
          src: (v.currentSrc || '').slice(0, 40), playError: v.__playError || null};
};
const ready = v => v.error || (v.readyState >= 4 && v.duration > 0 && v.videoWidth > 0 &&
                               state(v).played > 0);
const wait = v => new Promise(resolve => {
  v.muted = true;
  if (v.paused) v.play().catch(e => { v.__playError = String(e); });
  const poll = () => {
    if (ready(v) || performance.now() - start > timeoutMs) resolve(state(v));
    else setTimeout(poll, 100);
  };
  poll();
});
Promise.all(videos.map(wait)).then(done, e => done([{error: String(e)}]));
"""
# Pauses a cell's video at the frame of step `step` (its frame rate from the mp4's frames: the
# notebook records one frame a step at 25 a second) and resolves once the frame is shown.
SEEK_JS = """
const [index, step, done] = arguments;
const video = document.querySelectorAll('.jp-Notebook .jp-Cell')[index].querySelector('video');
video.scrollIntoView({block: 'center'});
video.pause();
const shown = () => done({time: video.currentTime, error: video.error ? video.error.message : null});
video.addEventListener('seeked', () => requestAnimationFrame(() => setTimeout(shown, 200)),
                       {once: true});
video.currentTime = (step + 0.5) / 25;
"""
IMAGES_JS = """
const cell = document.querySelectorAll('.jp-Notebook .jp-Cell')[arguments[0]];
return [...cell.querySelectorAll('.jp-OutputArea-output img')].map(img => ({
  png: img.getAttribute('src').startsWith('data:image/png;base64,'), complete: img.complete,
  width: img.naturalWidth, height: img.naturalHeight}));
"""


def wait_for(condition, timeout: float, what: str, interval: float = 0.5):
    """Poll `condition()` until it returns something truthy; fail after `timeout` seconds."""
    deadline = time.monotonic() + timeout
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out after {timeout:.0f} s waiting for {what}")
        time.sleep(interval)


def screenshot(element, path: Path) -> Path:
    """A PNG of one element, scrolled into view first; asserted not blank."""
    element.parent.execute_script("arguments[0].scrollIntoView({block: 'center'})", element)
    element.screenshot(str(path))
    assert not blank(path), f"{path.name}: the screenshot is blank"
    return path


def saved_run(path: Path, counts: dict[int, int | None]) -> nbformat.NotebookNode | None:
    """The notebook as saved, once it holds this run: each code cell with the execution count
    the page shows (None for a cell that did not run)."""
    try:
        nb = nbformat.read(path, as_version=4)
    except Exception:  # noqa: BLE001 - not yet saved, or being written
        return None
    if len(nb.cells) <= max(counts) or any(
        nb.cells[i].get("execution_count") != count for i, count in counts.items()
    ):
        return None
    return nb


def red_bar_at_left(path: Path) -> bool:
    """Whether the screenshot of a CartPole frame shows the notebook's red edge mark at its left:
    most rows of its upper half red in the first 3% of the columns (the player's controls may
    cover the bottom)."""
    from PIL import Image

    with Image.open(path) as image:
        pixels = np.asarray(image.convert("RGB"), dtype=np.int64)
    upper = pixels[: len(pixels) // 2, : max(2, pixels.shape[1] * 3 // 100)]
    red = (upper[..., 0] > 170) & (upper[..., 1] < 90) & (upper[..., 2] < 90)
    return bool(red.any(axis=1).mean() > 0.8)


def blank(path: Path) -> bool:
    from PIL import Image

    with Image.open(path) as image:
        pixels = np.asarray(image.convert("L"), dtype=np.float64)
    return pixels.size == 0 or pixels.std() < 1.0


def click_menu(driver, menu: str, command: str) -> None:
    """Open a menu of the menu bar and click one of its items (by the command it runs)."""
    from selenium.webdriver.common.by import By

    bar = wait_for(
        lambda: [
            e for e in driver.find_elements(By.CSS_SELECTOR, ".lm-MenuBar-item") if e.text == menu
        ],
        30,
        f"the {menu} menu",
    )
    bar[0].click()
    item = wait_for(
        lambda: driver.find_elements(
            By.CSS_SELECTOR, f'.lm-Menu .lm-Menu-item[data-command="{command}"]'
        ),
        30,
        f"{command} in the {menu} menu",
    )
    item[0].click()


def run_all_cells(driver, plan: Plan, shots: Path) -> None:
    """Run > Run All Cells, by clicking the menus; return when every code cell has run and the
    kernel is idle (or stop waiting when execution stopped early, leaving cells unrun)."""
    click_menu(driver, "Run", "runmenu:run-all")

    def prompts() -> list[str]:
        shown = driver.execute_script(PROMPTS_JS)
        return [shown[i] or "" for i in plan.code]

    wait_for(lambda: any(p != "[ ]:" for p in prompts()), 60, "the first cell to start")

    def finished() -> bool:
        # No cell queued or running, and the kernel idle: twice, a moment apart.
        for _ in range(2):
            if driver.execute_script(STATUS_JS) != "idle" or any("*" in p for p in prompts()):
                return False
            time.sleep(1.0)
        return True

    try:
        wait_for(finished, RUN_ALL_TIMEOUT, "Run All Cells to finish", interval=2.0)
    except AssertionError:
        driver.save_screenshot(str(shots / "timeout.png"))
        shown = prompts()
        running = [plan.label(i) for i, p in zip(plan.code, shown, strict=True) if "*" in p]
        raise AssertionError(
            f"Run All Cells did not finish within {RUN_ALL_TIMEOUT:.0f} s; still queued or "
            f"running: {running[:5]}"
        ) from None


# --- fixtures ------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def kit(tmp_path_factory) -> Path:
    """The student kit as a TA makes it, unzipped, with the solution as its notebook."""
    base = tmp_path_factory.mktemp("browser-kit")
    archive = base / "lab3-student-kit.zip"
    done = subprocess.run(
        [sys.executable, "-m", "grader", "student-kit", str(archive)],
        cwd=REPO_ROOT,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    folder = base / "kit"
    with zipfile.ZipFile(archive) as zipped:
        zipped.extractall(folder)
    assert (folder / NOTEBOOK_NAME).is_file() and (folder / "grader").is_dir()
    # every cell completed, with the student notebook's index of its written questions
    completed = nbformat.read(DEFAULT_SOLUTION, as_version=4)
    completed.metadata["lab"] = nbformat.read(folder / NOTEBOOK_NAME, as_version=4).metadata["lab"]
    for cell in completed.cells:  # one answer a careless student gave: it counts, flagged short
        if cell.get("metadata", {}).get("lab", {}).get("answer") == SHORT_ANSWER:
            cell.source = "Yes."
    nbformat.write(completed, folder / NOTEBOOK_NAME)
    return folder


# --- 1. the lab in JupyterLab ---------------------------------------------------------------------


@pytest.mark.slow
def test_the_completed_lab_runs_in_jupyterlab_as_a_student_sees_it(kit, tmp_path):
    from selenium.webdriver.common.by import By

    shots = artifacts_dir("lab")
    for old in shots.glob("*"):
        old.unlink()
    plan = Plan(nbformat.read(kit / NOTEBOOK_NAME, as_version=4))
    assert plan.videos and plan.figures, "the notebook has no video or no figure cell"
    assert {q for qs in plan.checks.values() for q in qs} >= set(QUESTIONS)

    with (
        JupyterLab(kit, tmp_path / "jupyter", shots / "jupyterlab.log") as lab,
        chromium() as driver,
    ):
        started = time.monotonic()
        driver.get(lab.url(NOTEBOOK_NAME))
        wait_for(
            lambda: (
                len(driver.execute_script(CELLS_JS)) == len(plan.kinds)
                and driver.execute_script(STATUS_JS) == "idle"
            ),
            NOTEBOOK_OPEN_TIMEOUT,
            f"{NOTEBOOK_NAME}'s {len(plan.kinds)} cells and an idle kernel",
        )
        assert not driver.execute_script(DIALOGS_JS), "a dialog covers the notebook"
        cells = driver.execute_script(CELLS_JS)
        shown_kinds = ["code" if "jp-CodeCell" in c.get_attribute("class") else "" for c in cells]
        assert [k == "code" for k in shown_kinds] == [k == "code" for k in plan.kinds]

        # The kernel is the venv's: its python3 kernelspec, started with this Python.
        kernels = lab.kernel_commands()
        assert kernels and all(k[0] == sys.executable for k in kernels), kernels

        run_all_cells(driver, plan, shots)
        seconds = time.monotonic() - started
        driver.save_screenshot(str(shots / "window-after-run-all.png"))
        assert not driver.execute_script(DIALOGS_JS), "a dialog opened while the cells ran"

        # Every code cell ran.
        prompts = driver.execute_script(PROMPTS_JS)
        outputs = {i: driver.execute_script(OUTPUTS_JS, i) for i in plan.code}
        (shots / "outputs.txt").write_text(
            "".join(
                f"--- {plan.label(i)} {prompts[i]}\n"
                + "".join(f"[{o['mime']}]\n{o['text']}\n" for o in outs)
                for i, outs in outputs.items()
            )
        )
        counts = {
            i: int(m[1]) if (m := re.fullmatch(r"\[(\d+)\]:", prompts[i])) else None
            for i in plan.code
        }
        unrun = [plan.label(i) for i, count in counts.items() if count is None]

        # No cell shows an error. JupyterLab draws an error's traceback like stderr text (the
        # same mime type in the page), so which outputs are errors is read from the notebook,
        # saved from the UI (File > Save Notebook) as a student would.
        click_menu(driver, "File", "docmanager:save")
        saved = wait_for(
            lambda: saved_run(kit / NOTEBOOK_NAME, counts),
            120,
            f"{NOTEBOOK_NAME} saved with this run's outputs",
        )
        errors, stderr = {}, {}
        for i in plan.code:
            for output in saved.cells[i].outputs:
                if output.output_type == "error":
                    errors[plan.label(i)] = f"{output.ename}: {output.evalue}"
                elif output.output_type == "stream" and output.name == "stderr":
                    stderr[plan.label(i)] = stderr.get(plan.label(i), "") + output.text
        # Warnings (stderr, in red) are allowed; kept for whoever edits the notebook.
        (shots / "stderr.txt").write_text(
            "".join(f"--- {cell}\n{text}\n" for cell, text in stderr.items())
        )
        for cell, text in stderr.items():
            warnings.warn(f"{cell} shows stderr: {text[:300]}", stacklevel=1)
        assert not errors, f"cells show errors: {errors}"
        assert not unrun, f"cells that did not run: {unrun}"

        # Every check cell: all its public tests passed, no FAIL.
        for i, questions in plan.checks.items():
            text = "\n".join(o["text"] for o in outputs[i])
            tests = 0
            for question in questions:
                if question not in QUESTIONS:
                    assert "could not run" not in text, f"{plan.label(i)}: {text}"
                    if question == "answers":  # the required ones apart from the optional
                        assert "4 of 4 required answered; optional: 3 of 3" in text, text
                        short = f'short {SHORT_ANSWER}: 1 word ("Yes."): likely too short'
                        assert short in text, text  # flagged, yet answered
                    continue
                found = re.search(rf"(?m)^{question} self-check: (\d+) of (\d+) tests passed", text)
                assert found, f"{plan.label(i)}: no self-check summary for {question}: {text!r}"
                passed, total = int(found[1]), int(found[2])
                assert passed == total > 0, f"{plan.label(i)}: {text}"
                tests += total
            assert not re.search(r"(?m)^\s*FAIL\b", text), f"{plan.label(i)}: {text}"
            oks = len(re.findall(r"(?m)^  ok  ", text))
            if tests:  # (check("answers") lists its answers with ok lines of its own)
                assert oks == tests, f"{plan.label(i)}: {oks} ok lines for {tests} tests: {text}"
            screenshot(cells[i], shots / f"check-cell{i + 1:02d}-{'-'.join(questions)}.png")

        # Every video plays.
        seen_videos = {}
        for i, expected in plan.videos.items():
            states = driver.execute_async_script(VIDEOS_JS, i, VIDEO_TIMEOUT_MS)
            seen_videos[plan.label(i)] = states
            (shots / "videos.json").write_text(json.dumps(seen_videos, indent=1))
            assert len(states) >= expected, f"{plan.label(i)}: {len(states)} videos, not {expected}"
            for k, state in enumerate(states):
                assert state["error"] is None, f"{plan.label(i)} video {k + 1}: {state}"
                assert state["duration"] and state["duration"] >= 3, f"{plan.label(i)}: {state}"
                assert state["readyState"] == 4, f"{plan.label(i)} video {k + 1}: {state}"
                assert state["width"] > 0 and state["height"] > 0, f"{plan.label(i)}: {state}"
                assert state["played"] > 0, f"{plan.label(i)} video {k + 1} does not play: {state}"
            for k, video in enumerate(cells[i].find_elements(By.CSS_SELECTOR, "video")):
                screenshot(video, shots / f"video-cell{i + 1:02d}-{k + 1}.png")

        # The past-termination video where its predicted cart is out of view: the frame shows
        # the cart held at the screen's edge with the red bar, and the cell says from which step.
        past = plan.video_names[PAST_END_VIDEO]
        assert "the predicted cart left the screen on the" in "\n".join(
            o["text"] for o in outputs[past]
        ), outputs[past]
        fps = driver.execute_async_script(SEEK_JS, past, PAST_END_STEP)
        assert fps and fps["error"] is None, fps
        (video,) = cells[past].find_elements(By.CSS_SELECTOR, "video")
        shot = screenshot(video, shots / f"video-{PAST_END_VIDEO}-step{PAST_END_STEP}.png")
        assert red_bar_at_left(shot), f"{shot.name}: no red bar at the left edge of the frame"

        # Every figure is a PNG image that the browser decoded.
        for i, expected in plan.figures.items():
            images = driver.execute_script(IMAGES_JS, i)
            assert len(images) >= expected, (
                f"{plan.label(i)}: {len(images)} figures, not {expected}"
            )
            for image in images:
                assert image["png"] and image["complete"], f"{plan.label(i)}: {image}"
                assert image["width"] > 0 and image["height"] > 0, f"{plan.label(i)}: {image}"
            for k, img in enumerate(cells[i].find_elements(By.CSS_SELECTOR, ".jp-OutputArea img")):
                screenshot(img, shots / f"figure-cell{i + 1:02d}-{k + 1}.png")

    # The self-check that ran is the kit's own grader/ (imported from the notebook's folder), and
    # the videos were written beside the notebook.
    assert list((kit / "grader" / "__pycache__").glob("selfcheck.*.pyc")), "kit's grader unused"
    assert list((kit / "videos").rglob("*.mp4"))
    print(f"opened and ran {NOTEBOOK_NAME} in {seconds:.0f} s; screenshots in {shots}")


# --- 2. the feedback page --------------------------------------------------------------------------


def hostile_submission(folder: Path) -> Path:
    """The solution, with ATTACK in a written answer (and a javascript: link), as what
    simple_policy returns for p_random = 1, and as the message of an error raised by its last
    cell. Two cells raise an error, so both are on the page (it lists the first ten)."""
    from corpus import replace_function

    nb = nbformat.read(DEFAULT_SOLUTION, as_version=4)
    answer = next(c for c in nb.cells if c.get("metadata", {}).get("lab", {}).get("answer"))
    answer.source = f"My answer: {ATTACK} and [a link](javascript:window.__pwned=3)."
    replace_function(
        nb,
        "simple_policy",
        "def simple_policy(state, p_random):\n"
        f"    if p_random == 1:\n        return {ATTACK!r}\n"
        "    return 1 if state[2] > 0 else 0\n",
    )
    nb.cells.append(nbformat.v4.new_code_cell(f"raise ValueError({ATTACK!r})"))
    path = folder / "hostile.ipynb"
    nbformat.write(nb, path)
    return path


PAGE_JS = """
return {pwned: typeof window.__pwned === 'undefined' ? null : String(window.__pwned),
        ready: document.readyState, scripts: document.scripts.length,
        images: document.images.length,
        handlers: [...document.querySelectorAll('*')].flatMap(
            e => [...e.attributes].filter(a => a.name.startsWith('on')).map(a => a.name)),
        jsLinks: [...document.querySelectorAll('a')].filter(
            a => a.getAttribute('href') && /^\\s*javascript:/i.test(a.getAttribute('href'))).length,
        text: document.body.innerText};
"""


def test_a_feedback_page_runs_no_script_from_the_submission(tmp_path):
    from selenium.webdriver.common.by import By

    shots = artifacts_dir("feedback")
    notebook = hostile_submission(tmp_path)
    page = tmp_path / "feedback.html"
    done = subprocess.run(
        [sys.executable, "-m", "grader", "grade", str(notebook), "--html", str(page)],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=900,
        env={k: v for k, v in os.environ.items() if k != "LAB_GRADING"},
    )
    assert done.returncode == 0, done.stdout + done.stderr
    assert page.is_file()

    with chromium() as driver:
        driver.get(page.as_uri())
        # `load` comes after every image has loaded or failed, so an onerror would have run.
        wait_for(
            lambda: driver.execute_script("return document.readyState") == "complete", 60, "load"
        )
        seen = driver.execute_script(PAGE_JS)
        # the whole page in one picture: a window as tall as the page
        height = driver.execute_script("return document.documentElement.scrollHeight")
        driver.set_window_size(1400, min(max(height, 600), 10_000))
        driver.save_screenshot(str(shots / "feedback-page.png"))
        assert seen["pwned"] is None, f"the submission's script ran: window.__pwned={seen['pwned']}"
        assert seen["scripts"] == 0 and seen["images"] == 0, seen
        assert not seen["handlers"] and seen["jsLinks"] == 0, seen
        # The student reads what they wrote, as text: in their answer, in the value their
        # simple_policy returned, and in the error their last cell raised.
        script = "<script>window.__pwned=1</script>"
        answer = driver.find_element(By.CSS_SELECTOR, ".answer-text")
        assert answer.is_displayed() and ATTACK in answer.text, answer.text
        q2 = driver.find_element(By.ID, "Q2")
        assert q2.is_displayed() and f"returned str {script}" in q2.text, q2.text
        raised = [li for li in driver.find_elements(By.TAG_NAME, "li") if "ValueError" in li.text]
        assert raised and raised[0].is_displayed() and ATTACK in raised[0].text, seen["text"]
        for element, name in ((answer, "answer"), (q2, "q2"), (raised[0], "error")):
            screenshot(element, shots / f"feedback-{name}.png")


OVERVIEW_JS = """
const svg = document.querySelector('figure svg');
const box = svg ? svg.getBoundingClientRect() : null;
return {pwned: window.__pwned === undefined ? null : window.__pwned,
        scripts: document.scripts.length,
        svg: box ? [box.width, box.height] : null,
        bars: [...document.querySelectorAll('figure svg rect')].map(
            r => r.getBoundingClientRect().height),
        links: [...document.querySelectorAll('a')].map(a => a.href)};
"""


def test_the_class_overview_opens_from_its_folder_with_its_figures_and_links(tmp_path):
    """index.html as a lecturer opens it: from the graded folder (file://), no server. The
    histogram shows, every link leads to a file the batch wrote, and a file name that is HTML
    stays text."""
    from urllib.parse import unquote, urlparse

    from selenium.webdriver.common.by import By
    from test_overview import FIRST_TEST, SIGN, report

    from grader.batch import output_stem
    from grader.batch.overview import write_overview

    out = tmp_path / "graded"
    (out / "answers").mkdir(parents=True)
    (out / "answers" / "index.html").write_text("<title>answers</title>")
    (out / "gradebook.csv").write_text("file\n")
    graded = [(f"s{i}/lab3.ipynb", report(8, {FIRST_TEST: SIGN})) for i in range(3)]
    graded += [("right.ipynb", report(10)), (f"{ATTACK}.ipynb", report(0, status="timeout"))]
    for name, _ in graded:
        (out / f"{output_stem(name)}.html").write_text(f"<title>feedback {name[:2]}</title>")
    page = write_overview(out, graded, LAB)
    with chromium() as driver:
        driver.get(page.as_uri())
        wait_for(
            lambda: driver.execute_script("return document.readyState") == "complete", 60, "load"
        )
        seen = driver.execute_script(OVERVIEW_JS)
        driver.save_screenshot(str(artifacts_dir("overview") / "overview.png"))
        assert seen["pwned"] is None and seen["scripts"] == 0, seen
        assert seen["svg"] and min(seen["svg"]) > 100, seen["svg"]  # the histogram shows
        assert sum(1 for h in seen["bars"] if h > 0) == 3, seen["bars"]  # 0, 8 and 10
        targets = {Path(unquote(urlparse(link).path)) for link in seen["links"]}
        assert targets and all(target.is_file() for target in targets), targets
        assert {out / f"{output_stem(name)}.html" for name, _ in graded} <= targets
        assert ATTACK in driver.find_element(By.TAG_NAME, "body").text
        link = driver.find_element(By.LINK_TEXT, "s1/lab3.ipynb")
        link.click()
        wait_for(lambda: driver.title == "feedback s1", 30, "the feedback page")
