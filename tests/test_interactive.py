"""The interactive simulator and the user study: keys, design, store, analysis, HTTP, browser."""

import csv
import http.client
import json
import os
import shutil
import signal
import socket
import sqlite3
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request

import numpy as np
import pytest

from scr_mj.cli import main as run_cli
from scr_mj.interactive import analysis, server, sessions, simulation, study


# -- helpers ---------------------------------------------------------------------------------
def get(app, path="api/state"):
    with urllib.request.urlopen(app.url + path, timeout=5) as response:
        return json.load(response)


def post(app, action, body=None, headers=None):
    """POSTs JSON; returns (status, answer)."""
    request = urllib.request.Request(
        app.url + "api/" + action, data=json.dumps(body or {}).encode(),
        headers=headers or {"Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(request, timeout=5) as response:
            return response.status, json.load(response)
    except urllib.error.HTTPError as error:
        return error.code, json.load(error)


class Client:
    """One browser: keeps the session cookie the server sets and sends it back."""

    def __init__(self, app):
        self.app, self.cookie = app, None

    def request(self, method, path, body=None, headers=None):
        """Returns (status, decoded JSON answer)."""
        headers = {"Content-Type": "application/json", **(headers or {})}
        if self.cookie is not None:
            headers["Cookie"] = self.cookie
        data = body if isinstance(body, bytes) or body is None else json.dumps(body).encode()
        connection = http.client.HTTPConnection("127.0.0.1", self.app.port, timeout=10)
        try:
            connection.request(method, "/" + path, body=data, headers=headers)
            response = connection.getresponse()
            answer = json.loads(response.read())
            set_cookie = response.getheader("Set-Cookie")
        finally:
            connection.close()
        if set_cookie is not None:
            pair = set_cookie.split(";", 1)[0]
            self.cookie = pair if pair.partition("=")[2] else None
        return response.status, answer

    def state(self):
        status, answer = self.request("GET", "api/state")
        assert status == 200, answer
        return answer

    def post(self, action, body=None, headers=None):
        return self.request("POST", "api/" + action, {} if body is None else body, headers)

    def wait_phase(self, phase, timeout=20):
        return wait_for(lambda: (s := self.state())["phase"] == phase and s, timeout,
                        f"phase {phase}")


def only_session(app):
    (session,) = app.sessions.sessions()
    return session


def wait_for(predicate, timeout, what):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        value = predicate()
        if value:
            return value
        time.sleep(0.05)
    raise AssertionError(f"timed out waiting for {what}")


# -- keys --------------------------------------------------------------------------------------
def test_keys_velocity_normalises_diagonals_and_cancels_opposites():
    kv = simulation.keys_velocity
    np.testing.assert_allclose(kv({"right": True}), [1, 0])
    np.testing.assert_allclose(kv({"up": True, "left": True}), [-0.5**0.5, 0.5**0.5])
    np.testing.assert_allclose(kv({"left": True, "right": True}), [0, 0])
    np.testing.assert_allclose(kv({"left": True, "right": True, "down": True}), [0, -1])
    np.testing.assert_allclose(kv({}), [0, 0])
    assert simulation.parse_keys({"up": True}) == {"up": True, "down": False, "left": False,
                                                   "right": False}
    with pytest.raises(ValueError, match="unknown key"):
        simulation.parse_keys({"jump": True})
    with pytest.raises(ValueError, match="true or false"):
        simulation.parse_keys({"up": 1})


# -- design ------------------------------------------------------------------------------------
@pytest.mark.parametrize("n", [2, 3, 4, 5])
def test_balanced_latin_square(n):
    rows = study.balanced_latin_square(n)
    assert len(rows) == (n if n % 2 == 0 else 2 * n)
    for row in rows:
        assert sorted(row) == list(range(n))
    for position in range(n):  # every condition equally often at every position
        counts = np.bincount([row[position] for row in rows], minlength=n)
        assert (counts == len(rows) // n).all()
    pairs = {}
    for row in rows:  # every ordered pair directly after each other equally often
        for a, b in zip(row, row[1:], strict=False):
            pairs[a, b] = pairs.get((a, b), 0) + 1
    assert len(pairs) == n * (n - 1) and len(set(pairs.values())) == 1


def test_participant_orders_are_counterbalanced_and_reproducible():
    policies = ["ib", "sarl", "scr"]
    orders = [study.participant_order(policies, i, seed=7)[1] for i in range(12)]
    assert orders == [study.participant_order(policies, i, seed=7)[1] for i in range(12)]
    for block in (orders[:6], orders[6:]):
        for position in range(3):
            assert sorted(o[position] for o in block) == sorted(policies * 2)
    assert study.labels(3) == ["A", "B", "C"] and study.labels(28)[26:] == ["AA", "AB"]


def test_rating_validation():
    assert [study.validate_rating(v) for v in (1, 10, "7", 4.0)] == [1, 10, 7, 4]
    for bad in (0, 11, 5.5, True, None, "seven", [3]):
        with pytest.raises(ValueError, match="whole number from 1 to 10"):
            study.validate_rating(bad)


# -- store -------------------------------------------------------------------------------------
def fake_record(policy="orca"):
    outcome = {"end": "time_limit", "duration": 1.0, "human_time": None,
               "robot_goal_time": None, "collision_steps": 0, "discomfort_steps": 0,
               "min_distance": 1.2, "robot_path_length": 1.0}
    return {"outcome": outcome, "trajectory": {"t": [0.0, 0.25], "policy": policy},
            "started_at": time.time(), "ended_at": time.time()}


def test_store_is_transactional_and_survives_a_killed_server(tmp_path):
    db = tmp_path / "s.sqlite"
    # A server process killed (SIGKILL) mid-study, right after its first rated trial.
    code = (
        "import os, signal, sys, time\n"
        "from scr_mj.interactive import study\n"
        "record = {'outcome': {'end': 'time_limit', 'duration': 1.0, 'human_time': None,"
        " 'robot_goal_time': None, 'collision_steps': 0, 'min_distance': 1.0},"
        " 'trajectory': {'t': [0.0]}}\n"
        f"s = study.StudyStore({str(db)!r}, ['orca', 'linear'], seed=3)\n"
        "plan = s.participant('P1')\n"
        "s.record_trial(plan['id'], 0, plan['order'][0], 6, record)\n"
        "os.kill(os.getpid(), signal.SIGKILL)\n"
    )
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    done = subprocess.run([sys.executable, "-c", code], cwd=root, timeout=60)
    assert done.returncode == -signal.SIGKILL
    store = study.StudyStore(db, ["linear", "orca"])  # same set, any order
    assert store.seed == 3
    assert (store._db.execute("PRAGMA journal_mode").fetchone()[0]).lower() == "wal"
    plan = store.participant("P1")  # comes back: continues with the next trial
    assert plan["done"] == [0] and plan["next"] == 1
    assert store.ratings() == [("P1", plan["order"][0], 6)]
    # A bad rating or a second rating of the same trial writes nothing.
    with pytest.raises(ValueError, match="whole number"):
        store.record_trial(plan["id"], 1, plan["order"][1], 11, fake_record())
    with pytest.raises(ValueError, match="already rated"):
        store.record_trial(plan["id"], 0, plan["order"][0], 5, fake_record())
    assert store.counts() == {"participants": 1, "completed": 0, "trials": 1}
    store.record_trial(plan["id"], 1, plan["order"][1], 9, fake_record())
    assert store.counts()["completed"] == 1
    row = store._db.execute("SELECT trajectory, outcome FROM trials WHERE position = 1").fetchone()
    assert json.loads(row[0])["t"] == [0.0, 0.25] and json.loads(row[1])["end"] == "time_limit"
    store.close()
    with pytest.raises(ValueError, match="holds a study of policies"):
        study.StudyStore(db, ["orca", "sarl"])


# -- analysis ----------------------------------------------------------------------------------
def hand_rm_anova(y):
    """F, df of a one-way repeated-measures ANOVA of y (subjects x conditions), by the sums of
    squares: conditions, subjects, and the residual (interaction) as error."""
    n, k = y.shape
    grand = y.mean()
    ss_cond = n * ((y.mean(axis=0) - grand) ** 2).sum()
    ss_subj = k * ((y.mean(axis=1) - grand) ** 2).sum()
    ss_err = ((y - grand) ** 2).sum() - ss_cond - ss_subj
    df1, df2 = k - 1, (k - 1) * (n - 1)
    return (ss_cond / df1) / (ss_err / df2), df1, df2


def test_analysis_matches_hand_computed_f(tmp_path, capsys):
    rng = np.random.RandomState(0)
    policies = ["ib", "sarl", "scr"]
    n = 14
    y = np.clip(np.round(np.array([5.0, 5.0, 7.5]) + rng.randn(n, 1) + 1.6 * rng.randn(n, 3)),
                1, 10)
    path = tmp_path / "ratings.csv"
    with open(path, "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["participant", "policy", "rating"])
        for i in range(n):
            for j in rng.permutation(3):
                writer.writerow([f"P{i}", policies[j], int(y[i, j])])
        writer.writerow(["incomplete", "ib", 3])  # rated one policy only: left out
    f_hand, df1, df2 = hand_rm_anova(y)
    out = tmp_path / "box.png"
    assert run_cli(["study", "analyze", str(path), "--out", str(out)]) == 0
    text = capsys.readouterr().out
    assert f"F({df1}, {df2}) = {f_hand:.3f}" in text and "1 incomplete left out" in text
    result = analysis.analyze(path)
    assert result["anova"]["F"] == pytest.approx(f_hand, rel=1e-9)
    for j, name in enumerate(policies):
        q1, med, q3 = np.percentile(y[:, j], [25, 50, 75])
        s = result["stats"][name]
        assert (s["q1"], s["median"], s["q3"]) == pytest.approx((q1, med, q3))
    from PIL import Image

    with Image.open(out) as image:
        assert image.format == "PNG" and image.size[0] > 200
    assert not [p for p in os.listdir(tmp_path) if p.endswith(".tmp")]

    # The same ratings through a study database.
    db = tmp_path / "s.sqlite"
    with study.StudyStore(db, policies, seed=1) as store:
        for i in range(n):
            plan = store.participant(f"P{i}")
            for position, name in enumerate(plan["order"]):
                store.record_trial(plan["id"], position, name,
                                   int(y[i, policies.index(name)]), fake_record(name))
    assert analysis.analyze(db)["anova"]["F"] == pytest.approx(f_hand, rel=1e-9)


def test_analysis_bad_input(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("participant,policy,rating\nP1,ib,11\n")
    assert run_cli(["study", "analyze", str(bad)]) == 2
    assert "line 2: the rating must be a whole number from 1 to 10, got '11'" in \
        capsys.readouterr().err
    assert run_cli(["study", "analyze", str(tmp_path / "none.sqlite")]) == 2
    assert "does not exist" in capsys.readouterr().err


# -- command line and HTTP ---------------------------------------------------------------------
def test_cli_bad_input(tmp_path, capsys):
    assert run_cli(["interactive", "--policy", "nope", "--no-browser"]) == 2
    assert "unknown policy 'nope'; available:" in capsys.readouterr().err
    assert run_cli(["study", "serve", "--policies", "orca,nope", "--no-browser",
                    "--db", str(tmp_path / "s.sqlite")]) == 2
    assert "unknown policy 'nope'" in capsys.readouterr().err
    assert run_cli(["study", "serve", "--policies", "orca", "--no-browser"]) == 2
    assert "at least 2 policies" in capsys.readouterr().err
    assert run_cli(["study", "serve", "--policies", "orca,orca", "--no-browser"]) == 2
    assert "listed twice" in capsys.readouterr().err
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        assert run_cli(["interactive", "--policy", "orca", "--no-browser",
                        "--port", str(port)]) == 2
        assert f"port {port} is already in use" in capsys.readouterr().err
        db = tmp_path / "busy.sqlite"
        assert run_cli(["study", "serve", "--policies", "orca,linear", "--no-browser",
                        "--port", str(port), "--db", str(db)]) == 2
        assert f"port {port} is already in use" in capsys.readouterr().err
        assert not db.exists()


def test_http_study_flow_and_bad_requests(tmp_path):
    db = tmp_path / "s.sqlite"
    with server.study_app("orca,linear", db=str(db), seed=5, port=0, time_limit=0.5) as app:
        app.start()
        browser = Client(app)
        state = browser.state()
        assert state["phase"] == "welcome" and state["next_code"] == "P001"
        assert browser.post("start")[0] == 403  # no participant: no session in this browser
        assert browser.post("participant", {"code": "bad code!"})[0] == 400
        assert browser.cookie is None
        assert browser.post("participant", {}) == (200, {"ok": True, "participant": "P001"})
        assert browser.cookie.startswith(f"scr_mj_session_{app.port}=")
        assert browser.post("start") == (200, {"ok": True})
        state = browser.wait_phase("rating")
        assert state["label"] == "A" and state["sim"]["outcome"]["end"] == "time_limit"
        assert state["trial"] == "P001:0"
        assert "orca" not in json.dumps(state) and "linear" not in json.dumps(state)
        status, answer = browser.post("rate", {"trial": "P001:0", "rating": 11})
        assert status == 400 and answer["error"] == \
            "the rating must be a whole number from 1 to 10, got 11"
        assert browser.post("rate", {"rating": 4})[0] == 400  # which trial?
        assert browser.post("rate", {"trial": "P001:0", "rating": 4}) == \
            (200, {"ok": True, "rating": 4})
        assert browser.post("rate", {"trial": "P001:0", "rating": 4})[0] == 409  # rated
        state = browser.state()
        assert state["phase"] == "ready" and state["label"] == "B" and state["trial"] == "P001:1"
        # Guards: a POST that is not JSON, a foreign Host header, an unknown action.
        assert browser.post("start", headers={"Content-Type": "text/plain"})[0] == 415
        assert browser.post("start", headers={"Host": "evil.example:80"})[0] == 403
        assert browser.post("launch")[0] == 404
        for path in ("static/../server.py", "static/%2e%2e/server.py", "../study.py"):
            assert browser.request("GET", path)[0] == 404  # no path leads out of static/
    rows = sqlite3.connect(db).execute(
        "SELECT p.code, t.position, t.label, t.policy, t.rating, t.session FROM trials t "
        "JOIN participants p ON p.id = t.participant_id").fetchall()
    order = study.participant_order(["orca", "linear"], 0, seed=5)[1]
    token = browser.cookie.partition("=")[2]
    assert rows == [("P001", 0, "A", order[0], 4, sessions.session_id(token))]


# -- the browser -------------------------------------------------------------------------------
CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
                  "--no-first-run", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--window-size=1100,760")


def find_chromium():
    browser = next(filter(None, map(shutil.which, ("chromium", "chromium-browser",
                                                   "google-chrome"))), None)
    driver = shutil.which("chromedriver")
    return browser, driver


@pytest.fixture(scope="module")
def browser():
    webdriver = pytest.importorskip("selenium.webdriver",
                                    reason="selenium is not installed (pip install selenium)")
    from selenium.webdriver.chrome.service import Service

    binary, driver_path = find_chromium()
    if not (binary and driver_path):
        pytest.skip("Chromium and chromedriver are not installed (Debian: apt-get install "
                    "chromium chromium-driver; .ci/run installs them)")
    options = webdriver.ChromeOptions()
    for flag in CHROMIUM_FLAGS:
        options.add_argument(flag)
    profile = tempfile.mkdtemp(prefix="scr-mj-chromium-")
    options.add_argument(f"--user-data-dir={profile}")
    options.binary_location = binary
    driver = webdriver.Chrome(options=options, service=Service(driver_path))
    try:
        yield driver
    finally:
        driver.quit()
        shutil.rmtree(profile, ignore_errors=True)


def displayed(driver, element_id) -> bool:
    from selenium.common.exceptions import NoSuchElementException

    try:
        return driver.find_element("id", element_id).is_displayed()
    except NoSuchElementException:
        return False


def hold(driver, key, seconds):
    from selenium.webdriver.common.action_chains import ActionChains

    ActionChains(driver).key_down(key).perform()
    time.sleep(seconds)
    ActionChains(driver).key_up(key).perform()


def test_browser_study_trial_rating_reaches_the_database(browser, tmp_path):
    from selenium.webdriver.common.keys import Keys

    db = tmp_path / "study.sqlite"
    with server.study_app("orca,linear", db=str(db), seed=11, port=0, time_limit=2.5) as app:
        app.start()
        browser.get(app.url)
        browser.find_element("id", "code").send_keys("E2E")
        browser.find_element("id", "begin").click()
        wait_for(lambda: displayed(browser, "start"), 5, "Start")
        browser.find_element("id", "start").click()
        session = only_session(app)
        wait_for(lambda: session.flow["phase"] == "running", 5, "the trial")
        x0 = session.sim.snapshot()["path"][-1][1][0]
        hold(browser, Keys.ARROW_RIGHT, 1.0)
        moved = session.sim.snapshot()["path"][-1][1]
        assert moved[0] > x0 + 0.3 and abs(moved[1]) < 0.05  # walked right
        stats = browser.execute_script("return window.scrStats")
        # The page draws and polls the server continuously (a stalled loop shows 0-2); how
        # fast depends on the machine's load, a speed figure for benchmarks, not a test.
        assert stats["errors"] == 0 and stats["fps"] >= 5 and stats["pollHz"] >= 5, stats
        wait_for(lambda: displayed(browser, "rate-7"), 5, "the rating buttons")
        assert "robot A" in browser.find_element("id", "rating-question").text
        browser.find_element("id", "rate-7").click()
        browser.find_element("id", "submit-rating").click()
        wait_for(lambda: session.flow["phase"] == "ready", 5, "the next trial")
        cookies = {c["name"]: c for c in browser.get_cookies()}
        cookie = cookies[app.cookie_name]
        assert cookie["httpOnly"] and cookie["sameSite"] == "Strict"
        assert browser.execute_script("return document.cookie") == ""  # hidden from scripts
        assert cookie["value"] == session.token
    rows = sqlite3.connect(db).execute(
        "SELECT p.code, t.label, t.policy, t.rating, t.trajectory, t.session FROM trials t "
        "JOIN participants p ON p.id = t.participant_id").fetchall()
    assert len(rows) == 1
    code, label, policy, rating, trajectory, session_id = rows[0]
    assert (code, label, rating) == ("E2E", "A", 7)
    assert session_id == sessions.session_id(cookie["value"])
    assert policy == study.participant_order(["orca", "linear"], 0, seed=11)[1][0]
    traj = json.loads(trajectory)
    assert len(traj["t"]) == 11 and "r" in "".join(traj["keys"])  # 2.5 s of 0.25 s steps
    assert traj["humans"][-1][0][0] > -3.5


def test_browser_interactive_page(browser):
    with server.interactive_app("linear", port=0, time_limit=1.5) as app:
        app.start()
        browser.get(app.url)
        wait_for(lambda: displayed(browser, "start"), 5, "the page")
        hold(browser, " ", 0.05)  # Space starts a trial (and opens this browser's session)
        wait_for(lambda: len(app.sessions) == 1, 5, "the session")
        session = only_session(app)
        wait_for(lambda: session.flow["phase"] == "running", 5, "the trial")
        hold(browser, "w", 0.75)  # WASD: up
        assert session.sim.snapshot()["path"][-1][1][1] > 0.3
        wait_for(lambda: displayed(browser, "again"), 5, "the outcome")
        assert "Time is up" in browser.find_element("id", "outcome").text
        assert "robot policy: linear" in browser.find_element("id", "subtitle").text


# -- request bodies ----------------------------------------------------------------------------
def raw_post(app, action, body: bytes, headers=None):
    """POSTs raw bytes with the given headers (Content-Length: the body's unless given)."""
    connection = http.client.HTTPConnection("127.0.0.1", app.port, timeout=10)
    try:
        connection.putrequest("POST", "/api/" + action)
        headers = {"Content-Type": "application/json", "Content-Length": str(len(body)),
                   **(headers or {})}
        for name, value in headers.items():
            connection.putheader(name, value)
        connection.endheaders(body)
        response = connection.getresponse()
        return response.status, json.loads(response.read())
    finally:
        connection.close()


def test_json_body_limits():
    from scr_mj.interactive import jsonbody

    assert jsonbody.nesting_depth(b'{"a": "[[[[", "b": [{"c": "]]"}]}') == 3
    assert jsonbody.nesting_depth(b'"\\"[[' * 10) == 0  # an unterminated string: no brackets
    assert jsonbody.parse(b"") == {} and jsonbody.parse(b' {"up": true} ') == {"up": True}
    assert jsonbody.parse(str(2**53).encode()) == 2**53 and jsonbody.parse(b"1.5e308") == 1.5e308
    for raw in (str(2**53 + 1).encode(), b"-1e309", b"[1e999]", b"NaN"):
        with pytest.raises(jsonbody.BodyError, match="out of range|not JSON"):
            jsonbody.parse(raw)
    assert jsonbody.check_length(None) == 0 and jsonbody.check_length(" 12 ") == 12
    for header, status in (("1_000", 400), ("\u0661", 400), ("65537", 413), ("9" * 5000, 413)):
        with pytest.raises(jsonbody.BodyError) as error:
            jsonbody.check_length(header)
        assert error.value.status == status and len(str(error.value)) <= 200


BAD_BODIES = [  # (action, body, status, words of the error)
    ("rate", b'{"trial": "P001:0", "rating": ' + b"[" * 5000 + b"]" * 5000 + b"}", 400,
     "nested 5001 levels deep"),
    ("keys", b"[" * 60_000, 400, "nested 60000 levels deep"),
    ("rate", b'{"trial": "P001:0", "rating": 1e400}', 400, "1e400 is out of range"),
    ("rate", b'{"trial": "P001:0", "rating": ' + b"7" * 400 + b"}", 400, "400 digits"),
    ("participant", b'{"code": ' + b"1" * 10_000 + b"}", 400, "10000 digits"),
    ("keys", b'{"up": NaN}', 400, "NaN is not JSON"),
    ("keys", b'{"up": -Infinity}', 400, "-Infinity is not JSON"),
    ("keys", b'{"up": tru', 400, "not JSON"),
    ("keys", b'{"up": "\xff"}', 400, "not UTF-8"),
    ("participant", b'{"code": ["P1"]}', 400, "must be a string"),
    ("participant", b'{"code": "P1", "admin": true}', 400, "does not take 'admin'"),
    ("participant", b'"P1"', 400, "takes a JSON object, got str"),
    ("keys", b" " * (64 * 1024 + 1), 413, "the limit is 65536"),
]


@pytest.mark.parametrize("mode", ["study", "interactive"])
def test_bodies_the_servers_cannot_take_get_a_4xx_naming_the_problem(tmp_path, mode):
    make = (lambda: server.study_app("orca,linear", db=str(tmp_path / "s.sqlite"), port=0)) \
        if mode == "study" else (lambda: server.interactive_app("linear", port=0))
    with make() as app:
        app.start()
        for action, body, status, words in BAD_BODIES:
            if mode == "interactive" and action != "keys":
                action = "start"  # its one action with a body (which must be {})
                if words in ("must be a string", "does not take 'admin'"):
                    words = "start does not take"
            got, answer = raw_post(app, action, body)
            assert got == status and words in answer["error"], (action, body[:60], answer)
            assert len(answer["error"]) <= 200
        for length, status in (("-1", 400), ("1e3", 400), ("+5", 400), ("99" * 40, 413),
                               (str(64 * 1024 + 1), 413)):
            got, answer = raw_post(app, "keys", b"{}", {"Content-Length": length})
            assert got == status and "Content-Length" in answer["error"] or \
                "the limit is" in answer["error"], (length, answer)
        got, answer = raw_post(app, "keys", b"2\r\n{}\r\n0\r\n\r\n",
                               {"Transfer-Encoding": "chunked"})
        assert got == 411 and "Content-Length" in answer["error"]
        # A request line the base class refuses is answered in JSON too.
        with socket.create_connection(("127.0.0.1", app.port), timeout=5) as s:
            s.sendall(b"BREW /pot HTTP/1.0\r\n\r\n")
            head, _, body = s.makefile("rb").read().partition(b"\r\n\r\n")
        assert head.startswith(b"HTTP/1.0 405") and b"Allow: GET, HEAD, POST" in head
        assert "'BREW' is not allowed" in json.loads(body)["error"]
        assert Client(app).state()["mode"] == mode  # still serving


# -- the study's settings ----------------------------------------------------------------------
def test_study_refuses_a_restart_with_other_settings(tmp_path, capsys):
    db = str(tmp_path / "s.sqlite")
    with server.study_app("orca,linear", db=db, seed=2, port=0, time_limit=5.0):
        pass
    with server.study_app("linear,orca", db=db, port=0, time_limit=5):  # the same settings
        pass
    with pytest.raises(ValueError) as refused:
        server.study_app("orca,linear", db=db, port=0, time_limit=7.0, dynamics="kinematic")
    message = str(refused.value)
    assert "other settings" in message and "--allow-settings-change" in message
    assert "dynamics: 'dynamic' recorded, 'kinematic' now" in message
    assert "time_limit: 5.0 recorded, 7.0 now" in message
    # The command line refuses it too, before serving anything.
    assert run_cli(["study", "serve", "--policies", "orca,linear", "--db", db, "--port", "0",
                    "--no-browser", "--time-limit", "9"]) == 2
    assert "time_limit: 5.0 recorded, 9.0 now" in capsys.readouterr().err
    # Told to, it continues with the new settings and records the change.
    with server.study_app("orca,linear", db=db, port=0, time_limit=7.0,
                          allow_settings_change=True) as app:
        store = app.controller.store
        assert store.settings["time_limit"] == 7.0 and store.seed == 2
        (changes,) = store._db.execute(
            "SELECT value FROM meta WHERE key = 'settings_changes'").fetchone()
        (change,) = json.loads(changes)
        assert change["differences"] == ["time_limit: 5.0 recorded, 7.0 now"]
        assert change["before"]["time_limit"] == 5.0 and change["after"]["time_limit"] == 7.0
    with server.study_app("orca,linear", db=db, port=0, time_limit=7.0):  # now the recorded
        pass
    with pytest.raises(ValueError, match="seed 2, not 3"):  # the design never changes
        server.study_app("orca,linear", db=db, port=0, time_limit=7.0, seed=3,
                         allow_settings_change=True)


def test_study_settings_compare_weights_by_content(tmp_path):
    a, b = tmp_path / "a.pt", tmp_path / "b.pt"
    a.write_bytes(b"weights one")
    b.write_bytes(b"weights two")
    settings = server.study_settings([("sarl", str(a)), ("orca", None)])
    assert settings["weights_sha256"]["sarl"] == study.weights_sha256(a)
    moved = tmp_path / "moved.pt"
    moved.write_bytes(a.read_bytes())
    assert study.settings_differences(
        settings, server.study_settings([("sarl", str(moved)), ("orca", None)])) == []
    (difference,) = study.settings_differences(
        settings, server.study_settings([("sarl", str(b)), ("orca", None)]))
    assert difference.startswith("weights_sha256.sarl: ")
    db = tmp_path / "s.sqlite"
    study.StudyStore(db, ["sarl", "orca"], settings=settings).close()
    with pytest.raises(ValueError, match="weights_sha256.sarl"):
        study.StudyStore(db, ["sarl", "orca"],
                         settings=server.study_settings([("sarl", str(b)), ("orca", None)]))


SCHEMA_1 = """
CREATE TABLE meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE participants (id INTEGER PRIMARY KEY, code TEXT NOT NULL UNIQUE,
    latin_row INTEGER NOT NULL, policy_order TEXT NOT NULL, created_at TEXT NOT NULL,
    completed_at TEXT);
CREATE TABLE trials (id INTEGER PRIMARY KEY,
    participant_id INTEGER NOT NULL REFERENCES participants(id), position INTEGER NOT NULL,
    label TEXT NOT NULL, policy TEXT NOT NULL, weights TEXT,
    rating INTEGER NOT NULL CHECK (rating BETWEEN 1 AND 10), started_at TEXT, ended_at TEXT,
    rated_at TEXT NOT NULL, end_reason TEXT, duration REAL, human_time REAL,
    robot_goal_time REAL, collision_steps INTEGER, min_distance REAL, outcome TEXT NOT NULL,
    trajectory TEXT NOT NULL, UNIQUE (participant_id, position));
"""


def test_a_schema_1_study_database_opens_and_is_migrated(tmp_path):
    """A database of the version before browser sessions (schema 1, written here with that
    version's SQL) is read as it is by the analysis and migrated when served again."""
    db = tmp_path / "old.sqlite"
    old = sqlite3.connect(db)
    old.executescript(SCHEMA_1)
    order = study.participant_order(["orca", "linear"], 0, seed=4)[1]
    for key, value in {"schema_version": 1, "policies": ["orca", "linear"], "seed": 4,
                       "created_at": "2024-01-01T00:00:00+00:00",
                       "settings": {"task": "crossing_90", "weights": {"orca": None,
                                                                       "linear": None},
                                    "dynamics": "dynamic", "time_limit": 0.5}}.items():
        old.execute("INSERT INTO meta VALUES (?, ?)", (key, json.dumps(value)))
    old.execute("INSERT INTO participants VALUES (1, 'P001', 0, ?, 'x', NULL)",
                (json.dumps(order),))
    old.execute("INSERT INTO trials (participant_id, position, label, policy, rating, rated_at,"
                " outcome, trajectory) VALUES (1, 0, 'A', ?, 6, 'x', '{}', '{}')", (order[0],))
    old.commit()
    old.close()
    with study.StudyStore(db) as store:  # analysis: read only, nothing changed
        assert store.ratings() == [("P001", order[0], 6)]
    assert json.loads(sqlite3.connect(db).execute(
        "SELECT value FROM meta WHERE key = 'schema_version'").fetchone()[0]) == 1
    with server.study_app("orca,linear", db=str(db), port=0, time_limit=0.5) as app:
        app.start()
        browser = Client(app)
        assert browser.post("participant", {"code": "P001"})[0] == 200  # resumes at trial B
        assert browser.state()["trial"] == "P001:1"
        browser.post("start")
        browser.wait_phase("rating")
        assert browser.post("rate", {"trial": "P001:1", "rating": 8})[0] == 200
    connection = sqlite3.connect(db)
    assert json.loads(connection.execute(
        "SELECT value FROM meta WHERE key = 'schema_version'").fetchone()[0]) == 2
    assert connection.execute("SELECT position, rating, session IS NULL FROM trials "
                              "ORDER BY position").fetchall() == [(0, 6, 1), (1, 8, 0)]
    connection.execute("UPDATE meta SET value = '3' WHERE key = 'schema_version'")
    connection.commit()
    with pytest.raises(ValueError, match="newer scr_mj"):
        study.StudyStore(db, ["orca", "linear"])


# -- several participants at once ---------------------------------------------------------------
def test_two_participants_at_once_each_rate_only_their_own_trials(tmp_path):
    db = tmp_path / "s.sqlite"
    with server.study_app("orca,linear", db=str(db), seed=8, port=0, time_limit=1.0) as app:
        app.start()
        alice, bob, mallory = Client(app), Client(app), Client(app)
        assert alice.post("participant", {})[1]["participant"] == "P001"
        assert bob.post("participant", {})[1]["participant"] == "P002"
        assert alice.cookie != bob.cookie and len(app.sessions) == 2
        # A code in use in another browser is refused; a browser in the study cannot re-enter.
        assert mallory.post("participant", {"code": "P001"})[0] == 409
        assert alice.post("participant", {"code": "P009"})[0] == 409
        assert alice.post("keys", {"right": True}) == (200, {"ok": True})
        assert alice.post("start")[0] == 200 and bob.post("start")[0] == 200  # both walk
        a, b = alice.wait_phase("rating"), bob.wait_phase("rating")
        assert (a["trial"], b["trial"]) == ("P001:0", "P002:0")
        # Each has its own simulator: only Alice held a key, so only her human moved.
        assert a["sim"]["path"][-1][1][0] > -3.5 and b["sim"]["path"][-1][1][0] == -4.0
        # Cross-ratings are refused, and so is a rating without any session.
        assert bob.post("rate", {"trial": "P001:0", "rating": 1})[0] == 403
        assert mallory.post("rate", {"trial": "P001:0", "rating": 1})[0] == 403
        forged = Client(app)
        forged.cookie = f"{app.cookie_name}=P001"  # a guessed token
        assert forged.post("rate", {"trial": "P001:0", "rating": 1})[0] == 403
        assert bob.post("rate", {"trial": "P002:0", "rating": 3})[0] == 200
        assert alice.post("rate", {"trial": "P001:0", "rating": 9})[0] == 200
        assert bob.state()["trial"] == "P002:1" and alice.state()["trial"] == "P001:1"
        token = {c: c.cookie.partition("=")[2] for c in (alice, bob)}
    rows = sqlite3.connect(db).execute(
        "SELECT p.code, t.position, t.rating, t.session FROM trials t JOIN participants p "
        "ON p.id = t.participant_id ORDER BY p.code").fetchall()
    assert rows == [("P001", 0, 9, sessions.session_id(token[alice])),
                    ("P002", 0, 3, sessions.session_id(token[bob]))]


def test_sessions_are_bounded_expire_and_resume_by_code(tmp_path):
    db = tmp_path / "s.sqlite"
    with server.study_app("orca,linear", db=str(db), port=0, time_limit=0.5, max_sessions=2,
                          session_idle=0.5) as app:
        app.start()
        first, second, third = Client(app), Client(app), Client(app)
        assert first.post("participant", {"code": "A1"})[0] == 200
        assert second.post("participant", {"code": "B1"})[0] == 200
        status, answer = third.post("participant", {"code": "C1"})
        assert status == 503 and "2 sessions open" in answer["error"]
        assert app.controller.store.counts()["participants"] == 2  # C1 not registered
        time.sleep(0.8)  # nobody is heard from: both sessions go idle
        second.state()
        assert third.post("participant", {"code": "C1"})[0] == 200  # an idle one was closed
        state = first.state()
        assert state["phase"] == "welcome" and "session has ended" in state["notice"]
        assert first.cookie is None  # the server cleared it
        time.sleep(0.8)
        assert first.post("participant", {"code": "A1"})[1] == {"ok": True, "participant": "A1"}
        assert first.state()["trial"] == "A1:0"  # continues where it stood


def test_interactive_browsers_play_at_once(tmp_path):
    with server.interactive_app("linear", port=0, time_limit=1.0) as app:
        app.start()
        one, two = Client(app), Client(app)
        assert one.state()["phase"] == "ready" and one.cookie is None
        assert one.post("keys", {"up": True})[0] == 403  # no session before the first Start
        assert one.post("start")[0] == 200 and two.post("start")[0] == 200
        assert one.state()["phase"] == "running" and two.state()["phase"] == "running"
        assert one.post("start")[0] == 400  # already running, in this browser
        assert one.wait_phase("done")["trials"] == 1 and two.wait_phase("done")["trials"] == 1
        assert len(app.sessions) == 2
