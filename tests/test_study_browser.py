"""A study end to end in real headless browsers (Debian's chromium, playwright): three
participants answer through the page at the same time, each in their own browser; the server
is killed with SIGKILL midway and restarted; every accepted answer survives; the coin-flipping
participant is flagged; the report shows agreement with its interval, per-participant accuracy
and the plots."""

import json
import math
import shutil
import signal
import socket
import subprocess
import sys
import threading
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


def _serve(study, port, queries=None):
    args = [sys.executable, "-m", "enquery.cli", "study", "serve", "--out", str(study),
            "--port", str(port)]
    if queries is not None:
        args += ["--queries", str(queries), "--participants", "3"]
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.time() + 90
    while time.time() < deadline:
        try:
            socket.create_connection(("127.0.0.1", port), timeout=0.5).close()
            return proc
        except OSError:
            if proc.poll() is not None:
                raise RuntimeError(proc.stderr.read() if proc.stderr else "server died") from None
            time.sleep(0.2)
    proc.kill()
    raise RuntimeError("the study server did not start")


def _choice(shown, rng, careful):
    """A careful participant rejects a collision, else prefers the wider berth to the person
    (the oracle's preference, from what the page shows); the other flips a coin."""
    if not careful:
        return "a" if rng.random() < 0.5 else "b"

    def berth(seg):
        hx, hy = seg["scene"]["human"][:2]
        return min(math.hypot(x - hx, y - hy) for x, y in seg["xy"])

    a, b = shown["a"], shown["b"]
    crash = (a["outcome"] == "collision", b["outcome"] == "collision")
    if crash[0] != crash[1]:
        return "b" if crash[0] else "a"
    return "a" if berth(a) >= berth(b) else "b"


def _participant(link, careful, seed, stop_after, errors, answered, resume):
    """One participant in their own browser: answer until ``stop_after`` answers (None: all),
    then wait for ``resume`` (the server restart), reload and finish."""
    rng = np.random.default_rng(seed)
    try:
        with playwright.sync_playwright() as pw:
            browser = pw.chromium.launch(executable_path=CHROMIUM, args=FLAGS)
            page = browser.new_page()
            page.goto(link)
            status = page.locator("#status")
            playwright.expect(status).to_contain_text("Pair 1 of")
            count = 0
            while True:
                shown = page.evaluate("current")
                if shown["done"]:
                    break
                if stop_after is not None and count == stop_after:
                    answered.append(count)
                    resume.wait(120)
                    page.reload()
                    playwright.expect(status).to_contain_text(f"({count} answered)")
                    stop_after = None
                    continue
                page.keyboard.press(_choice(shown, rng, careful))
                count += 1
                nxt = (f"Pair {shown['position'] + 1} of" if shown["position"] < shown["total"]
                       else "answered. Thank you")
                playwright.expect(status).to_contain_text(nxt)
            browser.close()
    except Exception as exc:  # reported by the test thread
        errors.append(exc)


def test_three_participants_at_once_with_a_kill_in_the_middle(tmp_path):
    pool = rollout(GoToGoalController(), evaluation_scenes(4, 5), max_steps=60)
    write_queries(tmp_path / "q", write_pool(tmp_path / "pool", pool),
                  segment_queries(pool, 8, 20, np.random.default_rng(0)), method="bl")
    study, port = tmp_path / "study", _free_port()
    server = _serve(study, port, tmp_path / "q")
    tokens = json.loads((study / "tokens.json").read_text())
    links = {p: f"http://127.0.0.1:{port}/p/{t}" for p, t in tokens.items()}
    errors, answered, resume = [], [], threading.Event()
    threads = [threading.Thread(target=_participant, args=(links[p], careful, k, 5, errors,
                                                           answered, resume))
               for k, (p, careful) in enumerate(zip(links, (True, True, False), strict=True))]
    for t in threads:
        t.start()
    deadline = time.time() + 180
    while len(answered) < 3 and not errors and time.time() < deadline:
        time.sleep(0.2)
    assert not errors, errors
    journal = study / "answers.journal.jsonl"
    assert len(journal.read_text().splitlines()) == 1 + 3 * 5  # the header, 15 answers
    server.send_signal(signal.SIGKILL)
    server.wait(timeout=10)
    server = _serve(study, port)  # the same folder: the same plan, tokens and answers
    resume.set()
    for t in threads:
        t.join(240)
    assert not errors, errors
    out, err = server.communicate(timeout=60)  # all answered: it exports and exits
    assert server.returncode == 0, err
    rows = [json.loads(line) for line in journal.read_text().splitlines()[1:]]
    plan = json.loads((study / "study.json").read_text())
    per_person = {p["participant"]: len(p["items"]) for p in plan["participants"]}
    assert len(rows) == sum(per_person.values())  # nothing lost, nothing twice
    assert len({(r["participant"], r["item"]) for r in rows}) == len(rows)
    assert all(r["response_ms"] is not None and r["response_ms"] >= 0 for r in rows)
    assert "p03: labels" in out and "FLAGGED" in out.split("p03:")[1].splitlines()[0]
    assert "FLAGGED" not in out.split("p01:")[1].splitlines()[0]
    for p in ("p01", "p02", "p03"):
        labels = read_labels(study / "datasets" / f"labels_{p}")
        assert len(labels.preferences) == 8
    report = subprocess.run([sys.executable, "-m", "enquery.cli", "study", "report", str(study),
                             "--resamples", "200"], capture_output=True, text=True, timeout=300)
    assert report.returncode == 0, report.stderr
    text = (study / "report" / "report.md").read_text()
    assert "Flagged by the attention checks: **p03**" in text
    assert "not flagged: Krippendorff's alpha (interval) = **1.00**" in text  # the two agree
    assert "95 % bootstrap interval" in text and "| p01 | 8 |" in text
    for fig in ("agreement", "response_times", "teachers", "reward_models"):
        assert (study / "report" / f"{fig}.png").stat().st_size > 5000
