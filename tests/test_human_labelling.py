"""The labelling page end to end in a real headless browser (Debian's chromium, playwright).

Label three queries, kill the server with SIGKILL, restart it: the three answers are kept and
the page shows the fourth query; finishing the rest writes the label dataset.
"""

import os
import shutil
import signal
import socket
import subprocess
import sys
import time

import numpy as np
import pytest

from enquery.datasets.pool import write_pool
from enquery.envs import evaluation_scenes
from enquery.queries.dataset import read_labels, write_queries
from enquery.queries.segments import segment_queries
from enquery.rollouts import rollout
from enquery.rollouts.scripted import GoToGoalController

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")
playwright = pytest.importorskip("playwright.sync_api")
pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(CHROMIUM is None, reason="Debian's chromium is not installed")]
FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _start(queries, out, port):
    proc = subprocess.Popen(
        [sys.executable, "-m", "enquery.cli", "label", "--labels.teacher", "human", "--queries",
         str(queries), "--out", str(out), "--port", str(port)],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 60
    while time.time() < deadline:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
            return proc
        except OSError:
            if proc.poll() is not None:
                raise RuntimeError(proc.stderr.read() if proc.stderr else "server died") from None
            time.sleep(0.2)
    proc.kill()
    raise RuntimeError("the labelling server did not start")


def test_label_three_kill_restart_resume(tmp_path):
    pool = rollout(GoToGoalController(), evaluation_scenes(4, 3), max_steps=60)
    pool_v = write_pool(tmp_path / "pool", pool)
    write_queries(tmp_path / "q", pool_v, segment_queries(pool, 6, 20, np.random.default_rng(0)),
                  method="bl")
    out, port = tmp_path / "labels", _free_port()
    url = f"http://127.0.0.1:{port}/"
    server = _start(tmp_path / "q", out, port)
    with playwright.sync_playwright() as pw:
        browser = pw.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
        page = browser.new_page()
        status = page.locator("#status")
        page.goto(url)
        playwright.expect(status).to_contain_text("Query 1 of 6")
        page.click("#play")
        for key, nxt in (("a", 2), ("b", 3), ("e", 4)):
            page.keyboard.press(key)
            playwright.expect(status).to_contain_text(f"Query {nxt} of 6")
        journal = out.with_name("labels.journal.jsonl")
        assert len(journal.read_text().splitlines()) == 1 + 3  # the header, three answers
        os.kill(server.pid, signal.SIGKILL)
        server.wait(timeout=10)
        server = _start(tmp_path / "q", out, port)
        page.reload()
        playwright.expect(status).to_contain_text("Query 4 of 6 (3 answered)")
        page.click("#answer-A")
        playwright.expect(status).to_contain_text("Query 5 of 6")
        page.keyboard.press("s")
        playwright.expect(status).to_contain_text("Query 6 of 6")
        page.keyboard.press("b")
        playwright.expect(status).to_contain_text("All 6 queries answered")
        browser.close()
    server.wait(timeout=30)  # the server stops by itself once everything is answered
    prefs = read_labels(out)
    assert prefs.version.manifest["teacher"] == "human"
    assert list(prefs.preferences.values()) == [1.0, 0.0, 0.5, 1.0, 0.0]  # the skip is left out
