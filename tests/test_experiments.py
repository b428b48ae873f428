"""The launchers' plumbing: config files, workdir safety, flag errors, reports (no training here;
the README's first command exercises the whole chain)."""
import json
import os
import subprocess
import sys

import jax
import pytest

import mia_jax
from experiments import common, report
from experiments.configs import mia, scaling, transfer

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def test_every_config_validates_and_bad_names_are_refused():
  for v in mia.VARIANTS:
    common.validate(mia.get_config(v))
  common.validate(scaling.get_config('size_5m,frac_0.25'))
  common.validate(transfer.get_config('clear_2h'))
  for bad, fn in (('tinyy', mia.get_config), ('size_7m,frac_1', scaling.get_config),
                  ('drum_3h', transfer.get_config)):
    with pytest.raises(ValueError, match='valid|want|unknown'):
      fn(bad)


def test_gpu_window_builds_and_validates():
  c = mia.get_config('gpu_window')
  assert 'gpu_window' in mia.VARIANTS
  common.validate(c)
  assert c.data.source == 'stream' and c.train.bf16
  assert 14e6 < mia_jax.count_parameters(c) < 18e6  # size_16m
  state = jax.eval_shape(lambda k: mia_jax.create_train_state(c, k), jax.random.key(0))
  assert state.carry is not None  # carried memory over the stream's consecutive windows


def test_bad_value_is_named():
  c = mia.get_config('tiny')
  c.data.fraction = 1.5
  with pytest.raises(SystemExit, match='data.fraction'):
    common.validate(c)


def test_workdir_keeps_its_config_and_refuses_another(tmp_path):
  w = str(tmp_path / 'run')
  a = common.resolve_config(mia.get_config('tiny'), w)
  assert common.resolve_config(None, w).train.steps == a.train.steps  # resume with --workdir alone
  b = mia.get_config('tiny')
  b.train.steps = 7
  with pytest.raises(SystemExit, match='train.steps: 200 -> 7'):
    common.resolve_config(b, w)
  assert common.resolve_config(b, w, overwrite=True).train.steps == 7
  with pytest.raises(SystemExit, match='holds no run'):
    common.resolve_config(None, str(tmp_path / 'empty'))


def test_misspelt_key_fails_before_any_work(tmp_path):
  w = tmp_path / 'w'
  p = subprocess.run([
      sys.executable, '-m', 'experiments.run', '--workdir',
      str(w), '--config', 'experiments/configs/mia.py:tiny', '--config.train.stepz=3'
  ],
                     cwd=ROOT,
                     capture_output=True,
                     text=True,
                     timeout=120)
  assert p.returncode != 0
  assert 'stepz' in p.stderr and 'Traceback' not in p.stderr
  assert not w.exists()


def test_stages_resume(tmp_path):
  s = common.Stages(str(tmp_path))
  s.mark('generate', seconds=1.0)
  assert common.Stages(str(tmp_path)).is_done('generate')
  assert not common.Stages(str(tmp_path)).is_done('train')


def _fake_run(w, frac, success):
  os.makedirs(os.path.join(w, 'eval'), exist_ok=True)
  with open(os.path.join(w, 'metrics.jsonl'), 'w') as f:
    for step in (10, 20, 30):
      f.write(
          json.dumps({
              'step': step,
              'loss/total': 3.0 / step,
              'val/loss/total': 4.0 / step
          }) + '\n')
    f.write('{"step": 40, "train/lo')  # a line cut by a crash is skipped
  res = {
      pol: {
          p: {
              'success': s,
              'ci95': [max(0, s - .1), min(1, s + .1)],
              'n': 10
          } for p in ('go', 'lift')
      } for pol, s in (('agent', success), ('expert', 1.0), ('random', 0.0))
  }
  res['info'] = {'params': int(1e6 / frac)}
  with open(os.path.join(w, 'eval', 'results.json'), 'w') as f:
    json.dump(res, f)
  with open(os.path.join(w, 'config.json'), 'w') as f:
    json.dump({'data': {'fraction': frac}}, f)


def test_report_and_compare(tmp_path):
  runs = []
  for i, frac in enumerate((0.25, 0.5, 1.0)):
    w = str(tmp_path / f'r{i}')
    _fake_run(w, frac, 0.2 * (i + 1))
    runs.append(w)
  md = open(report.report_run(runs[0])).read()
  assert 'losses.png' in md and 'probes.png' in md
  assert os.path.getsize(os.path.join(runs[0], 'report', 'losses.png')) > 1000
  assert 'Agent / expert success averaged over probes: 0.200' in md
  assert os.path.getsize(os.path.join(runs[0], 'report', 'probes.png')) > 1000
  cmp_md = open(report.report_compare(runs, str(tmp_path / 'cmp'))).read()
  assert cmp_md.count('| ') >= 3 and os.path.exists(tmp_path / 'cmp' / 'scaling.png')


def test_publish_run_and_ablation(tmp_path):
  """publish turns evaluated workdirs into a committable folder with the numbers the issue asks."""
  from experiments import publish
  runs = {}
  for name, s in (('baseline', 0.6), ('no_cr', 0.45), ('flat', 0.3)):
    w = str(tmp_path / name)
    _fake_run(w, 1.0, s)
    cfg = {
        'variant': name,
        'train': {
            'batch_size': 32,
            'unroll': 16
        },
        'data': {
            'source': 'stream',
            'env': 'tiny'
        }
    }
    json.dump(cfg, open(os.path.join(w, 'config.json'), 'w'))
    res = json.load(open(os.path.join(w, 'eval', 'results.json')))
    res['info'].update(step=100, device='FakeGPU', episodes=10)
    json.dump(res, open(os.path.join(w, 'eval', 'results.json'), 'w'))
    runs[name] = w
  with open(os.path.join(runs['baseline'], 'metrics.jsonl'), 'a') as f:
    f.write('\n' + json.dumps({'step': 100, 'loss/total': 0.1, 'wall_s': 120.0}) + '\n')
  json.dump([{
      'step': s,
      'frames': s * 4096,
      'hours': s * 4096 / 54000,
      'mean': s / 200,
      'probes': {
          'go': s / 100,
          'lift': 0.0
      }
  } for s in (50, 100)], open(os.path.join(runs['baseline'], 'eval', 'curve.json'), 'w'))
  out = tmp_path / 'results'
  publish.main(['--workdir', runs['baseline'], '--name', 'b', '--root', str(out)])
  s = json.load(open(out / 'b' / 'summary.json'))
  # 100 steps x 32 x 16 x 8 frames; 15 Hz -> hours
  assert s['frames'] == 100 * 32 * 16 * 8 and abs(s['hours_of_play'] - s['frames'] / 54000) < 1e-9
  assert s['device'] == 'FakeGPU' and s['train_wall_s'] == 120.0
  assert abs(s['agent_over_expert'] - 0.6) < 1e-9 and s['probes_above_random'] == 2
  md = open(out / 'b' / 'README.md').read()
  assert '0.600' in md and 'curve.png' in md and (out / 'b' / 'curve.png').stat().st_size > 1000
  # the curve stopped before the evaluated step 100 was scored: publish adds that point
  json.dump([{
      'step': 50,
      'frames': 50 * 4096,
      'hours': 1.0,
      'mean': 0.25,
      'probes': {
          'go': 0.5,
          'lift': 0.0
      }
  }], open(os.path.join(runs['baseline'], 'eval', 'curve.json'), 'w'))
  publish.main(['--workdir', runs['baseline'], '--name', 'b2', '--root', str(out)])
  curve = json.load(open(out / 'b2' / 'curve.json'))
  assert [c['step'] for c in curve] == [50, 100] and abs(curve[1]['mean'] - s['mean_agent']) < 1e-9
  publish.main(
      ['--ablation', *(f'{k}={w}' for k, w in runs.items()), '--name', 'abl', '--root',
       str(out)])
  table = {r['variant']: r for r in json.load(open(out / 'abl' / 'ablations.json'))}
  assert abs(table['flat']['drop'] - 0.3) < 1e-9 and abs(table['no_cr']['drop'] - 0.15) < 1e-9
  assert (out / 'abl' / 'ablations.png').stat().st_size > 1000
  with pytest.raises(SystemExit, match='baseline'):
    publish.publish_ablation({'flat': runs['flat']}, str(out / 'x'))


def test_publish_plots_the_in_training_probe_rows(tmp_path):
  """`probe/<name>` rows of metrics.jsonl (train.probe_every) become train_curve.{json,png}."""
  from experiments import publish
  w = str(tmp_path / 'run')
  _fake_run(w, 1.0, 0.2)
  cfg = {'variant': 'cpu', 'train': {'batch_size': 8, 'unroll': 8, 'probe_episodes': 32}}
  json.dump(cfg, open(os.path.join(w, 'config.json'), 'w'))
  with open(os.path.join(w, 'metrics.jsonl'), 'a') as f:
    for step, go in ((500, 0.0), (1000, 0.25)):
      f.write('\n' + json.dumps({'step': step, 'probe/go': go, 'probe/lift': 0.5, 'probe/mean': 0}))
  publish.publish_run(w, str(tmp_path / 'out'))
  curve = json.load(open(tmp_path / 'out' / 'train_curve.json'))
  assert [(c['step'], c['probes']['go'], c['mean'], c['episodes']) for c in curve
         ] == [(500, 0.0, 0.25, 32), (1000, 0.25, 0.375, 32)]
  assert curve[1]['frames'] == 1000 * 8 * 8 * 8
  assert (tmp_path / 'out' / 'train_curve.png').stat().st_size > 1000
  assert 'train_curve.png' in open(tmp_path / 'out' / 'README.md').read()


def test_learning_curve_scores_earlier_checkpoints_with_curve_episodes(tmp_path, monkeypatch):
  """Every kept checkpoint gets a row; the main evaluation's step is reused, the others are
  scored with `eval.curve_episodes` episodes, and each row says how many it used; every
  checkpoint is one policy bound to its parameters, scored with one shared compile cache."""
  from experiments import evaluate
  from playhouse_mjx import evaluate as ev
  cfg = mia.get_config('cpu')
  calls = []
  monkeypatch.setattr(evaluate, 'checkpoint_steps', lambda c, w: [200, 400, 600])
  monkeypatch.setattr(evaluate, 'load_params', lambda c, w, step: ({'w': step}, step))
  made, caches = [], set()

  class Policy:

    def bind(self, params):
      return params

  monkeypatch.setattr(evaluate, 'agent_policy', lambda c, p: made.append(p) or Policy())

  def fake_evaluate(policy, probes, episodes, key, batch_size, ecfg, cache, compiler_options):
    calls.append((policy['w'], episodes, batch_size))
    caches.add(id(cache))
    return {p: {'success': policy['w'] / 1000} for p in probes}

  monkeypatch.setattr(ev, 'evaluate', fake_evaluate)
  known = {600: {p: {'success': 0.9} for p in cfg.eval.probes}}
  path = str(tmp_path / 'curve.json')
  rows = evaluate.learning_curve(cfg, 'unused', None, None, known, path)
  assert calls == [(200, 50, 50), (400, 50, 50)]  # step 600 came from `known`
  assert made == [None] and len(caches) == 1
  assert [r['episodes'] for r in rows] == [50, 50, 100]
  assert [round(r['mean'], 3) for r in rows] == [0.2, 0.4, 0.9]
  assert rows[1]['frames'] == 400 * 8 * 8 * 8 and json.load(open(path)) == rows


def test_env_tree_is_set_from_the_command_line_and_checked_before_work(tmp_path):
  """`--config.env.X` sets a Playhouse field; a bad value stops before the workdir is made."""
  w = tmp_path / 'w'
  p = subprocess.run([
      sys.executable, '-m', 'experiments.generate', '--workdir',
      str(w), '--config', 'experiments/configs/mia.py:tiny', '--config.env.num_objects=99'
  ],
                     cwd=ROOT,
                     capture_output=True,
                     text=True,
                     timeout=120)
  assert p.returncode != 0
  assert 'config.env.num_objects' in p.stderr and 'Traceback' not in p.stderr
  assert not w.exists()


def test_env_tree_is_saved_and_compared_on_resume(tmp_path):
  w = str(tmp_path / 'run')
  c = mia.get_config('tiny')
  c.env.num_objects = 5
  a = common.resolve_config(c, w)
  b = common.resolve_config(None, w)
  assert b.env.to_dict() == a.env.to_dict()  # tuples come back as tuples
  assert json.load(open(os.path.join(w, 'config.json')))['env']['num_objects'] == 5
  with pytest.raises(SystemExit, match='env.num_objects: 5 -> 6'):
    common.resolve_config(mia.get_config('tiny'), w)


def test_old_config_json_with_data_env_resumes_in_the_tree(tmp_path):
  """A workdir written when `data.env` named the house resumes with the same env config."""
  from playhouse_mjx import config as env_config
  w = tmp_path / 'old'
  w.mkdir()
  old = json.loads(common._to_json(mia.get_config('tiny')))
  del old['env']
  del old['loss']['bin_sigma']  # added later: such runs used hard labels
  old['data'].update(env='tiny', include_drum=True, include_clear=False, episode_steps=96)
  (w / 'config.json').write_text(json.dumps(old))
  cfg = common.resolve_config(None, str(w))
  want = env_config.tiny_config()
  want.enable_drum, want.episode_steps = True, 96
  assert cfg.env.to_dict() == common.config_from_json(want.to_json()).to_dict()
  assert 'env' not in cfg.data and env_config.house_name(cfg.env) == 'tiny'
  assert cfg.loss.bin_sigma == 0.0


def test_config_json_from_before_the_physics_switch_resumes(tmp_path):
  """A run saved before `env.physics` / `env.mjx_*` existed resumes on the kinematic backend
  (session 8: such a workdir failed validation with AttributeError 'physics')."""
  old = json.loads(common._to_json(mia.get_config('tiny')))
  for k in [k for k in old['env'] if k == 'physics' or k.startswith('mjx_')]:
    del old['env'][k]
  (tmp_path / 'config.json').write_text(json.dumps(old))
  cfg = common.resolve_config(None, str(tmp_path))
  assert cfg.env.physics == 'kinematic' and cfg.env.mjx_substeps == 4
  common.validate(cfg)
  assert common.resolve_config(mia.get_config('tiny'), str(tmp_path)).env.physics == 'kinematic'


def test_decoding_flag_scores_the_other_decoding_beside_the_run(tmp_path, monkeypatch):
  """`evaluate --decoding greedy` on a run trained with 'sample': the actor decodes greedily,
  results land in eval_greedy/ (eval/ untouched), the run's config.json is not changed."""
  from experiments import evaluate
  from playhouse_mjx import evaluate as ev
  w = str(tmp_path / 'run')
  cfg = common.resolve_config(mia.get_config('tiny'), w)
  seen = []
  monkeypatch.setattr(evaluate, 'load_params', lambda c, wd: ({}, 7))
  monkeypatch.setattr(evaluate, 'agent_policy', lambda c, p: seen.append(c.eval.decoding))
  monkeypatch.setattr(ev, 'evaluate', lambda *a, **k: {p: {'success': 0.5} for p in cfg.eval.probes})
  monkeypatch.setattr(ev, 'write_report', lambda *a, **k: None)
  cfg.eval.videos = 0
  out = evaluate.run(cfg, w, baselines=False, decoding_override='greedy')
  assert seen == ['greedy'] and out['step'] == 7
  res = json.load(open(os.path.join(w, 'eval_greedy', 'results.json')))
  assert res['info']['decoding'] == 'greedy'
  assert not os.path.exists(os.path.join(w, 'eval', 'results.json'))
  assert common.resolve_config(None, w).eval.decoding == 'sample'
  evaluate.run(cfg, w, baselines=False, decoding_override='sample')  # the run's own: eval/
  assert os.path.exists(os.path.join(w, 'eval', 'results.json')) and seen[-1] == 'sample'
  with pytest.raises(SystemExit, match='--curve'):
    evaluate.run(cfg, w, baselines=False, curve=True, decoding_override='greedy')
  heads = []  # --greedy_heads grab: sampled, the grab button by argmax; eval_greedy-grab/
  monkeypatch.setattr(evaluate, 'agent_policy', lambda c, p: heads.append(c.eval.greedy_heads))
  evaluate.run(cfg, w, baselines=False, greedy_heads_override=['grab'])
  assert heads == [('grab',)] and common.resolve_config(None, w).eval.greedy_heads == ()
  res = json.load(open(os.path.join(w, 'eval_greedy-grab', 'results.json')))
  assert res['info']['decoding'] == 'sample' and res['info']['greedy_heads'] == ['grab']
  with pytest.raises(SystemExit, match='greedy_heads'):
    evaluate.run(cfg, w, baselines=False, greedy_heads_override=['jump'])


def test_run_stops_after_a_preempted_training_and_resumes_it(tmp_path, monkeypatch):
  """A train stage ended by SIGTERM is not marked done: run exits saying how to resume, and the
  evaluation does not start on a half-trained agent."""
  from experiments import evaluate
  from experiments import generate
  from experiments import run as run_lib
  from experiments import train
  calls = []
  monkeypatch.setattr(generate, 'run', lambda c, w: calls.append('generate') or {})
  monkeypatch.setattr(train, 'run',
                      lambda c, w: calls.append('train') or {'stopped': 'SIGTERM at '
                                                                        'step 3'})
  monkeypatch.setattr(evaluate, 'run', lambda c, w: calls.append('evaluate') or {})
  w = str(tmp_path / 'run')
  cfg = common.resolve_config(mia.get_config('tiny'), w)
  with pytest.raises(SystemExit, match='SIGTERM'):
    run_lib.run(cfg, w)
  assert calls == ['generate', 'train']
  assert not common.Stages(w).is_done('train') and common.Stages(w).is_done('generate')


def test_reports_drop_the_rows_a_resume_logged_again(tmp_path):
  """Killed at step 45 with its last checkpoint at 40, a run resumed there logs 41-45 again: the
  report reads the resumed trajectory only; rows sharing a step (train, val, probe) all stay."""
  rows = [{'step': s, 'loss': 1.0} for s in (10, 20, 30, 40)] + [{'step': 40, 'val/loss': 2.0}]
  rows += [{'step': s, 'loss': 9.0} for s in (41, 43, 45)]  # the thrown-away steps
  rows += [{'step': s, 'loss': 0.5} for s in (41, 43, 45, 50)] + [{'step': 50, 'probe/go': 0.3}]
  with open(tmp_path / 'metrics.jsonl', 'w') as f:
    f.write(''.join(json.dumps(r) + '\n' for r in rows))
  got = report.read_metrics(str(tmp_path))
  assert [(r['step'], r.get('loss')) for r in got] == [(10, 1.0), (20, 1.0), (30, 1.0), (40, 1.0),
                                                       (40, None), (41, 0.5), (43, 0.5), (45, 0.5),
                                                       (50, 0.5), (50, None)]
  assert report.latest_rows(rows[:5]) == rows[:5]  # a run never resumed is read as written


def test_publish_adds_the_other_decoding_of_the_same_checkpoint(tmp_path):
  """`evaluate --decoding sample` beside a greedy run: publish shows both agent columns; an
  eval_sample of another step (stale) is left out."""
  from experiments import publish
  w = str(tmp_path / 'run')
  _fake_run(w, 1.0, 0.5)
  res = json.load(open(os.path.join(w, 'eval', 'results.json')))
  res['info'].update(step=100, device='cpu', episodes=10, decoding='greedy')
  json.dump(res, open(os.path.join(w, 'eval', 'results.json'), 'w'))
  other = json.loads(json.dumps(res))
  other['info']['decoding'] = 'sample'
  for r in other['agent'].values():
    r['success'] = 0.125
  os.makedirs(os.path.join(w, 'eval_sample'))
  json.dump(other, open(os.path.join(w, 'eval_sample', 'results.json'), 'w'))
  out = tmp_path / 'results'
  publish.main(['--workdir', w, '--name', 'r', '--root', str(out)])
  md = open(out / 'r' / 'README.md').read()
  assert '| probe | agent | agent (sample) | expert | random |' in md
  assert '0.12 [' in md and '| **mean** | 0.500 | 0.125 | 1.000 | 0.000 |' in md
  assert (out / 'r' / 'eval_sample.json').exists() and 'decoding `greedy`' in md
  other['info']['step'] = 50  # stale: another checkpoint
  json.dump(other, open(os.path.join(w, 'eval_sample', 'results.json'), 'w'))
  publish.main(['--workdir', w, '--name', 'r2', '--root', str(out)])
  assert 'agent (sample)' not in open(out / 'r2' / 'README.md').read()
  other['info']['step'] = 100  # --greedy_heads grab of the same checkpoint (eval_sample: stale)
  os.makedirs(os.path.join(w, 'eval_greedy-grab'))
  json.dump(other, open(os.path.join(w, 'eval_greedy-grab', 'results.json'), 'w'))
  publish.main(['--workdir', w, '--name', 'r3', '--root', str(out)])
  assert '| agent | agent (greedy-grab) | expert |' in open(out / 'r3' / 'README.md').read()


def test_xla_cpu_opt_level_migrates_from_old_and_interim_config_files(tmp_path):
  """Runs from before the key compile as they did (XLA's default 3); a config.json of the GPU run
  that had it under `eval` (experiments/results/gpu_act) loads with it at the top."""
  old = json.loads(common._to_json(mia.get_config('tiny')))
  del old['xla_cpu_opt_level']
  (tmp_path / 'config.json').write_text(json.dumps(old))
  assert common.resolve_config(None, str(tmp_path)).xla_cpu_opt_level == 3
  gpu = json.load(open(os.path.join(ROOT, 'experiments', 'results', 'gpu_act', 'config.json')))
  w = tmp_path / 'gpu'
  w.mkdir()
  (w / 'config.json').write_text(json.dumps(gpu))
  cfg = common.resolve_config(None, str(w))
  assert cfg.xla_cpu_opt_level == 1 and 'xla_cpu_opt_level' not in cfg.eval
  common.validate(cfg)


def test_data_file_formats_are_checked_and_old_config_files_resume_with_the_same_config(tmp_path):
  """`data.file_formats`: a value that leaves ArrayRecord out is named; a config.json from before
  the key resumes, and the same --config takes it up again (no "another config" refusal)."""
  c = mia.get_config('tiny')
  c.data.file_formats = ('tfrecord',)
  with pytest.raises(SystemExit, match="data.file_formats=.*'array_record',"):
    common.validate(c)
  c.data.file_formats = ('array_record',)
  common.validate(c)
  old = json.loads(common._to_json(mia.get_config('tiny')))
  del old['data']['file_formats']
  (tmp_path / 'config.json').write_text(json.dumps(old))
  assert common.resolve_config(None,
                               str(tmp_path)).data.file_formats == ('array_record', 'tfrecord')
  common.resolve_config(mia.get_config('tiny'), str(tmp_path))


def test_config_files_from_before_frame_timing_resume_with_what_those_runs_did(tmp_path):
  """A config.json without `data.window_offsets` or `env.expert_aim_per_frame` (runs before
  them) resolves to what those runs did: random window offsets, the expert turning at full
  speed; a frame-timed expert beside random offsets is the one pairing the trainer warns of."""
  old = json.loads(common._to_json(mia.get_config('playroom')))
  del old['data']['window_offsets'], old['env']['expert_aim_per_frame']
  (tmp_path / 'config.json').write_text(json.dumps(old))
  cfg = common.resolve_config(None, str(tmp_path))
  assert cfg.data.window_offsets is True and cfg.env.expert_aim_per_frame is False
  common.validate(cfg)
  common.resolve_config(mia.get_config('playroom'), str(tmp_path))  # the same config again


def test_published_params_round_trip_and_refuse_another_model(tmp_path):
  """publish writes the evaluated parameters alone; evaluate.load_params reads them from a folder
  with no checkpoints, and refuses a file of another model."""
  import numpy as np
  from experiments import evaluate
  cfg = mia.get_config('tiny')
  params = jax.tree.map(lambda x: np.full(x.shape, 0.5, x.dtype), evaluate._template(cfg).params)
  evaluate.save_published_params(params, 123, str(tmp_path / evaluate.PARAMS_FILE))
  got, step = evaluate.load_params(cfg, str(tmp_path))
  assert step == 123
  assert jax.tree.structure(got) == jax.tree.structure(params)
  assert all(np.array_equal(a, b) for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(params)))
  with pytest.raises(SystemExit, match='parameter'):
    evaluate.load_params(mia.get_config('cpu'), str(tmp_path))


@pytest.mark.parametrize('name,step,size', [('playroom_cpu', 10_808, 1_229_626),
                                            ('playroom_cpu_feedback_dagger', 22_000, 1_248_186),
                                            ('playroom_cpu_grabfb_dagger', 22_000, 1_236_690),
                                            ('playroom_cpu_dagger_volume', 24_000, 1_236_690)])
def test_the_published_playroom_runs_load_for_scoring_again(name, step, size):
  """Published runs carry their parameters: they load against their own config (as
  `experiments.evaluate --workdir COPY` does) with the step and size the run reports; the others
  have the sub-step feedback's extra parameters (all four fields, the grab alone)."""
  import numpy as np
  from experiments import evaluate
  pub = os.path.join(ROOT, 'experiments', 'results', name)
  cfg = common.resolve_config(None, pub)
  params, got = evaluate.load_params(cfg, pub)
  summary = json.load(open(os.path.join(pub, 'summary.json')))
  assert got == summary['step'] == step
  assert sum(x.size for x in jax.tree.leaves(params)) == summary['params'] == size
  assert all(np.isfinite(x).all() for x in jax.tree.leaves(params))


def test_publish_takes_baselines_from_a_run_on_the_same_episodes_only(tmp_path, capsys):
  """`publish --baselines_from B` for a run evaluated --nobaselines: B's expert and random rows
  join the tables when B played the same probe episodes (house, probes, episodes, seed); B with
  another eval.seed is refused with the reason."""
  from experiments import publish
  base, run = str(tmp_path / 'base'), str(tmp_path / 'run')
  for w in (base, run):
    _fake_run(w, 1.0, 0.5)
    cfg = {
        'env': {
            'num_rooms': 1
        },
        'eval': {
            'probes': ['go', 'lift'],
            'episodes': 10,
            'seed': 3,
            'batch_size': 10
        }
    }
    json.dump(cfg, open(os.path.join(w, 'config.json'), 'w'))
  res = json.load(open(os.path.join(run, 'eval', 'results.json')))
  for pol in ('expert', 'random'):
    del res[pol]
  res['agent']['lift']['answer_prior'] = {'share': 0.25, 'answer': 'red', 'answer_id': 0}
  json.dump(res, open(os.path.join(run, 'eval', 'results.json'), 'w'))
  out = tmp_path / 'results'
  publish.main(['--workdir', run, '--name', 'r', '--root', str(out), '--baselines_from', base])
  md = open(out / 'r' / 'README.md').read()
  assert '| probe | agent | expert | random | always one answer |' in md
  assert '| 0.25 (red) |' in md and f"`{base}`'s, on the same episodes" in md
  cfg['eval']['seed'] = 4
  json.dump(cfg, open(os.path.join(base, 'config.json'), 'w'))
  with pytest.raises(SystemExit) as e:
    publish.main(['--workdir', run, '--name', 'r2', '--root', str(out), '--baselines_from', base])
  assert e.value.code == 2 and 'its eval.seed differs' in capsys.readouterr().err


def test_run_with_dagger_rounds_trains_to_their_share_then_runs_them(tmp_path, monkeypatch):
  """`dagger.rounds` R > 0: experiments.run's train stage stops R * dagger.steps before the
  schedule's end and a dagger stage runs the rounds before the evaluation; rounds that would
  take the whole schedule are refused with the fix."""
  from experiments import dagger, evaluate, generate, train
  from experiments import run as run_lib
  calls = []
  monkeypatch.setattr(generate, 'run', lambda c, w: calls.append('generate') or {})
  monkeypatch.setattr(train, 'run', lambda c, w, stop_at=None: calls.append(('train', stop_at)))
  monkeypatch.setattr(dagger, 'run', lambda c, w: calls.append('dagger') or {})
  monkeypatch.setattr(evaluate, 'run', lambda c, w: calls.append('evaluate') or {})
  monkeypatch.setattr(run_lib.report, 'report_run', lambda w: 'report.md')
  cfg = mia.get_config('tiny')
  cfg.train.steps, cfg.dagger.rounds, cfg.dagger.steps = 200, 2, 50
  run_lib.run(common.resolve_config(cfg, str(tmp_path / 'a')), str(tmp_path / 'a'))
  assert calls == ['generate', ('train', 100), 'dagger', 'evaluate']
  cfg.dagger.rounds = 4
  with pytest.raises(SystemExit, match='leave no behavioural cloning steps'):
    run_lib.run(common.resolve_config(cfg, str(tmp_path / 'b')), str(tmp_path / 'b'))
