"""End to end in real headless Chromium: start the play server, open the URL it printed (with its
token; the page without it is refused), type, watch frames, judge, save.

Needs Debian's chromium + chromium-driver (/usr/bin/chromium, /usr/bin/chromedriver) and the
`selenium` package (test extra); skipped when they are missing. The server runs the dataset tests'
fake env with its fake expert by default, so the whole test takes well under a minute on 2 CPU
cores; PLAY_E2E_ENV=tiny runs the real tiny Playhouse with the scripted expert (its first compile
takes minutes on a CPU).
"""
from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time

import pytest

CHROMIUM, DRIVER = shutil.which('chromium') or '/usr/bin/chromium', shutil.which(
    'chromedriver') or '/usr/bin/chromedriver'
# CI (.ci/run) installs the browser and sets MIA_REQUIRE_BROWSER=1, so there a missing browser fails.
pytestmark = pytest.mark.skipif(
    not (os.path.exists(CHROMIUM) and os.path.exists(DRIVER)) and
    not os.environ.get('MIA_REQUIRE_BROWSER'),
    reason='needs Debian chromium and chromium-driver (apt-get install -y chromium chromium-driver)'
)
ENV = os.environ.get('PLAY_E2E_ENV', 'fake')
START_TIMEOUT = 60 if ENV == 'fake' else 900


def _start_server(out_dir, *extra):
  """The server's process, the base URL it printed and the token in that URL."""
  cmd = [
      sys.executable, '-m', 'experiments.play', '--env', ENV, '--port', '0', '--out', out_dir,
      '--third-person-hz', '2', *extra
  ]
  proc = subprocess.Popen(cmd,
                          stdout=subprocess.PIPE,
                          stderr=subprocess.STDOUT,
                          text=True,
                          cwd=os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
  t0 = time.time()
  lines = []
  while time.time() - t0 < 60:
    line = proc.stdout.readline()
    if not line:
      break
    lines.append(line)
    m = re.search(r'serving on (http://127\.0\.0\.1:\d+/)\?token=([\w-]+)\s', line)
    if m:
      return proc, m.group(1), m.group(2)
  proc.kill()
  raise AssertionError('server did not print its address:\n' + ''.join(lines))


def _driver():
  webdriver = pytest.importorskip('selenium.webdriver')
  from selenium.webdriver.chrome.service import Service
  opts = webdriver.ChromeOptions()
  opts.binary_location = CHROMIUM
  for flag in ('--headless', '--no-sandbox', '--disable-gpu', '--disable-quic', '--no-first-run',
               '--disable-background-networking', '--disable-component-update', '--disable-sync',
               '--disable-dev-shm-usage', '--window-size=1400,1000',
               f'--user-data-dir={tempfile.mkdtemp(prefix="chromium-play-")}'):
    opts.add_argument(flag)
  return webdriver.Chrome(service=Service(DRIVER), options=opts)


def _wait(fn, timeout, what):
  t0 = time.time()
  while time.time() - t0 < timeout:
    try:
      v = fn()
      if v:
        return v
    except Exception:  # pylint: disable=broad-except  (element not there yet)
      pass
    time.sleep(0.1)
  raise AssertionError(f'timed out after {timeout}s waiting for {what}')


def test_setter_session_end_to_end(tmp_path):
  from selenium.webdriver.common.by import By
  from selenium.webdriver.common.keys import Keys
  out = str(tmp_path / 'sessions')
  proc, url, token = _start_server(out)
  driver = None
  try:
    driver = _driver()
    driver.get(url + 'summary')  # without the token: refused, saying what to open
    assert 'open the URL the play server printed' in driver.find_element(By.TAG_NAME, 'body').text
    driver.get(f'{url}?token={token}')  # the printed URL; its cookie serves the tabs below
    overlay = driver.find_element(By.ID, 'overlay')
    # Until the env is compiled the page says so; then frames advance.
    _wait(lambda: 'hidden' in overlay.get_attribute('class'), START_TIMEOUT, 'compile to finish')
    frames = driver.find_element(By.ID, 'frames')
    _wait(lambda: int(frames.get_attribute('data-count')) >= 5, 30, 'first frames')
    n0 = int(frames.get_attribute('data-count'))
    # The page shows the rate, and warns exactly when it is below 90 % of the target. Whether the
    # fake env keeps real time depends on the machine's load (CI runs two test workers on 2 cores),
    # so the test checks that the warning agrees with the rate on the page, read in one snapshot.
    # The first status says 0 Hz: the rate is measured over each second of play.
    _wait(
        lambda: re.search(r'[1-9][\d.]* Hz \(target 15\)',
                          driver.find_element(By.ID, 'status').text), 20, 'the rate')
    snap = driver.execute_script("return [document.getElementById('status').textContent,"
                                 " document.getElementById('rate-warning').className,"
                                 " document.getElementById('rate-warning').textContent];")
    rate = float(re.search(r'([\d.]+) Hz \(target 15\)', snap[0]).group(1))
    warned = 'hidden' not in snap[1]
    if rate < 0.9 * 15:
      assert warned and 'slower than real time' in snap[2], snap
    elif rate >= 13.6:  # (the page shows the rate rounded to 0.1 Hz; 13.5 itself is ambiguous)
      assert not warned, snap
    step0 = int(driver.find_element(By.ID, 'status').get_attribute('data-step'))
    # Type an instruction (with an unknown word) and send it with Enter.
    box = driver.find_element(By.ID, 'text')
    box.send_keys('lift the red duck please zqxwv', Keys.ENTER)
    conv = driver.find_element(By.ID, 'conv')
    _wait(lambda: 'lift the red duck' in conv.text, 20, 'the instruction in the conversation')
    _wait(lambda: int(frames.get_attribute('data-count')) >= n0 + 10, 30, 'frames to advance')
    assert int(driver.find_element(By.ID, 'status').get_attribute('data-step')) > step0
    src = driver.find_element(By.ID, 'fp').get_attribute('src')
    assert src.startswith('blob:'), src
    # Mark the interaction a success.
    ok = driver.find_element(By.ID, 'ok')
    _wait(ok.is_enabled, 20, 'the judgement buttons')
    ok.click()
    _wait(lambda: 'marked success' in conv.text, 20, 'the judgement to be recorded')
    # A second client takes the solver role of the same game and walks forward with W.
    from selenium.webdriver.common.action_chains import ActionChains
    setter_tab = driver.current_window_handle
    driver.switch_to.new_window('tab')
    driver.get(url + '?role=solver')
    status = driver.find_element(By.ID, 'status')
    _wait(lambda: 'solver: human' in status.text, 20, 'the human to take over the solver')
    driver.find_element(By.ID, 'fp').click()
    ActionChains(driver).key_down('w').pause(1.0).key_up('w').perform()
    driver.close()
    driver.switch_to.window(setter_tab)
    box = driver.find_element(By.ID, 'text')
    notice = driver.find_element(By.ID, 'notice')
    # Overlong input is cut with a notice, never an error.
    box.send_keys('go ' * 60, Keys.ENTER)
    _wait(lambda: 'only the first 32' in notice.text, 20, 'the overlong-text notice')
    driver.find_element(By.ID, 'save').click()
    saved = driver.find_element(By.ID, 'saved')
    path = _wait(lambda: saved.get_attribute('data-path'), 30, 'the episode to be saved')
    # The summary page lists the judged prompt kind with a Wilson interval.
    driver.get(url + 'summary')
    table = driver.find_element(By.ID, 'summary').text
    assert 'lift' in table and '%' in table, table
  except Exception:
    if driver is not None:
      print('page conversation at failure:\n' + driver.find_element(By.ID, 'conv').text)
    raise
  finally:
    if driver is not None:
      driver.quit()
    proc.terminate()
    try:
      proc.wait(timeout=30)
    except subprocess.TimeoutExpired:
      proc.kill()
  # Files: the judgements file and the episode in the dataset format.
  print(proc.stdout.read()[-3000:])  # the server's log, shown when an assertion below fails
  sessions = os.listdir(out)
  assert len(sessions) == 1
  sdir = os.path.join(out, sessions[0])
  with open(os.path.join(sdir, 'judgements.jsonl')) as f:
    rows = [json.loads(line) for line in f]
  assert [r['human'] for r in rows] == ['success']
  assert rows[0]['kind'] == 'lift' and rows[0]['text'].startswith('lift the red duck')
  # (shards are renamed '-of-N' as later episodes are saved, so check the folder, not the name)
  assert os.path.dirname(path) == os.path.join(sdir, 'episodes')
  from playhouse_mjx.datasets import writer
  from playhouse_mjx.language import tokenizer
  ds = writer.open_dataset(os.path.join(sdir, 'episodes'))
  assert len(ds) >= 1
  ep = ds[rows[0]['episode_id']]  # the episode the judged interaction happened in
  assert int(ep['episode_metadata']['episode_id']) == rows[0]['episode_id']
  steps = ep['steps']
  assert len(steps) > 10
  assert steps[0]['is_first'] and steps[len(steps) - 1]['is_last']
  lift = tokenizer.encode('lift the red duck')[:4]
  texts = [steps[t]['observation']['text'] for t in range(len(steps))]
  assert any((t[:4] == lift).all() for t in texts), 'the typed instruction is in the observations'
  assert steps[0]['observation']['rgb'].shape == (72, 96, 3)
  # The human solver's W key: forward at full speed, no strafe, no look (the fake expert moves at
  # random, so this exact action is the human's).
  acts = [steps[t]['action'] for t in range(len(steps))]
  assert any(
      a['move'].tolist() == [50, 100] and a['look'].tolist() == [25, 25] and a['move_noop'] == 0
      for a in acts), 'the human solver\'s forward steps are recorded'
