// The play page: one websocket; frames arrive as binary JPEGs, everything else as JSON.
'use strict';
(function () {
  const $ = (id) => document.getElementById(id);
  const params = new URLSearchParams(location.search);
  let role = params.get('role') || '';
  // The server's token: from the printed URL (?token=) when the page was opened with it, else the
  // page came in on the HttpOnly cookie that URL set, which its requests then carry themselves.
  const token = params.get('token') || '';
  const withToken = (path) =>
    (token ? path + (path.includes('?') ? '&' : '?') + 'token=' + encodeURIComponent(token) : path);
  let ws = null, frames = 0, openIds = [], ready = false;
  const urls = {0: null, 1: null};
  const keys = new Set();
  const ctrl = {move: [0, 0], look: [0, 0], rotate: [0, 0, 0], push_pull: 0, grab: false};
  let mouseLook = [0, 0], wheel = 0;

  function connect() {
    const proto = location.protocol === 'https:' ? 'wss:' : 'ws:';
    const path = withToken(`/ws?role=${encodeURIComponent(role)}`);
    ws = new WebSocket(`${proto}//${location.host}${path}`);
    ws.binaryType = 'arraybuffer';
    ws.onmessage = (ev) => (typeof ev.data === 'string' ? onJson(JSON.parse(ev.data)) : onFrame(ev.data));
    ws.onclose = () => { $('status').textContent = 'disconnected: reconnecting…'; setTimeout(connect, 1000); };
  }

  function onFrame(buf) {
    const view = new Uint8Array(buf)[0];
    const blob = new Blob([buf.slice(1)], {type: 'image/jpeg'});
    const url = URL.createObjectURL(blob);
    const img = view === 0 ? $('fp') : $('tp');
    img.onload = () => { if (urls[view] && urls[view] !== url) URL.revokeObjectURL(urls[view]); urls[view] = url; };
    img.src = url;
    if (view === 0) { frames += 1; $('frames').dataset.count = frames; $('frames').textContent = frames + ' frames'; }
  }

  function addLine(l) {
    const div = document.createElement('div');
    div.className = 'line ' + l.who;
    const who = document.createElement('span'); who.className = 'who'; who.textContent = l.who + ':';
    const txt = document.createElement('span'); txt.className = 'text'; txt.textContent = l.text;
    div.append(who, txt);
    if (l.note) { const n = document.createElement('span'); n.className = 'note'; n.textContent = '(' + l.note + ')'; div.append(n); }
    $('conv').append(div);
    $('conv').scrollTop = $('conv').scrollHeight;
  }

  function onJson(m) {
    if (m.type === 'hello') {
      role = m.role;
      $('role').textContent = role + ' · ' + m.mode + ' mode';
      $('conv').textContent = '';
      (m.history || []).forEach(addLine);
      $('judging').classList.toggle('hidden', role !== 'setter' || m.mode !== 'setter');
      $('help').textContent = role === 'solver'
        ? 'Click the view, then: W/S forward/back · A/D strafe · arrows or drag the mouse: look · Space: grab/release · I/K U/O J/L: rotate held object · R/F or wheel: push/pull · Enter: type an answer'
        : (role === 'setter' ? 'Type an instruction or a question; after the solver is done, mark the interaction.' : 'Watching.');
      $('other-role').classList.toggle('hidden', !(m.mode === 'setter' && role === 'setter'));
      const canSay = role === 'setter' ? m.mode === 'setter' : role === 'solver';
      $('text').disabled = !canSay; $('send').disabled = !canSay;
    } else if (m.type === 'status') {
      ready = m.ready;
      $('overlay').classList.toggle('hidden', m.ready || !!m.error);
      if (m.error) { $('overlay').classList.remove('hidden'); $('overlay').textContent = m.error; }
      $('status').textContent = m.ready
        ? `episode ${m.episode} · step ${m.step}/${m.episode_steps} · ${m.rate_hz} Hz (target ${m.target_hz}) · solver: ${m.solver}` + (m.holding ? ' · holding' : '')
        : 'compiling…';
      // Never slow down silently: say so when the loop cannot keep real time.
      const slow = m.ready && m.realtime === false;
      $('rate-warning').classList.toggle('hidden', !slow);
      if (slow) {
        $('rate-warning').textContent = `slower than real time: ${m.rate_hz} of ${m.target_hz} steps/s ` +
          `(a step takes ${m.tick_ms} ms on this machine; game time runs slow)`;
      }
      $('tp-rate').textContent = m.ready ? `${m.third_person_hz} Hz, ${m.third_person_ms} ms a frame` : '';
      $('status').dataset.step = m.step;
      openIds = m.open_interactions || [];
      $('ok').disabled = $('fail').disabled = openIds.length === 0;
    } else if (m.type === 'line') {
      addLine(m);
    } else if (m.type === 'notice') {
      $('notice').textContent = m.text;
    } else if (m.type === 'interaction') {
      openIds.push(m.id); $('ok').disabled = $('fail').disabled = false;
    } else if (m.type === 'judged') {
      openIds = openIds.filter((i) => i !== m.id);
      $('ok').disabled = $('fail').disabled = openIds.length === 0;
    } else if (m.type === 'saved') {
      $('saved').textContent = 'saved: ' + m.path;
      $('saved').dataset.path = m.path;
    }
  }

  function send(obj) { if (ws && ws.readyState === 1) ws.send(JSON.stringify(obj)); }

  $('sayform').addEventListener('submit', (e) => {
    e.preventDefault();
    const t = $('text').value;
    if (t.trim()) send({type: 'say', text: t});
    $('text').value = '';
    if (role === 'solver') $('fp').focus();
  });
  const judge = (verdict) => send({type: 'judge', verdict, id: openIds.length ? openIds[openIds.length - 1] : null});
  $('ok').addEventListener('click', () => judge('success'));
  $('fail').addEventListener('click', () => judge('failure'));
  $('save').addEventListener('click', () => send({type: 'save'}));

  // --- solver controls ------------------------------------------------------------------------
  const typing = () => document.activeElement === $('text');
  const axis = (neg, pos) => (keys.has(pos) ? 1 : 0) - (keys.has(neg) ? 1 : 0);
  function update() {
    ctrl.move = [axis('a', 'd'), axis('s', 'w')];
    ctrl.look = [Math.max(-1, Math.min(1, axis('arrowleft', 'arrowright') + mouseLook[0])),
                 Math.max(-1, Math.min(1, axis('arrowdown', 'arrowup') + mouseLook[1]))];
    ctrl.rotate = [axis('k', 'i'), axis('o', 'u'), axis('l', 'j')];
    ctrl.push_pull = Math.max(-1, Math.min(1, axis('f', 'r') + wheel));
  }
  document.addEventListener('keydown', (e) => {
    if (role !== 'solver' || typing()) return;
    const k = e.key.toLowerCase();
    if (k === 'enter') { $('text').focus(); e.preventDefault(); return; }
    if (k === ' ') { if (!e.repeat) ctrl.grab = !ctrl.grab; e.preventDefault(); }
    else keys.add(k);
    if (k.startsWith('arrow')) e.preventDefault();
  });
  document.addEventListener('keyup', (e) => keys.delete(e.key.toLowerCase()));
  window.addEventListener('blur', () => keys.clear());
  let drag = null;
  $('fp').addEventListener('mousedown', (e) => { drag = [e.clientX, e.clientY]; $('fp').focus(); e.preventDefault(); });
  window.addEventListener('mouseup', () => { drag = null; mouseLook = [0, 0]; });
  window.addEventListener('mousemove', (e) => {
    if (!drag) return;
    mouseLook = [(e.clientX - drag[0]) / 40, -(e.clientY - drag[1]) / 40];
    drag = [e.clientX, e.clientY];
  });
  $('fp').addEventListener('wheel', (e) => { wheel = e.deltaY < 0 ? 1 : -1; e.preventDefault(); }, {passive: false});
  setInterval(() => {
    if (role !== 'solver') return;
    update();
    send(Object.assign({type: 'controls'}, ctrl));
    mouseLook = [mouseLook[0] * 0.5, mouseLook[1] * 0.5];
    wheel = 0;
  }, 66);

  $('other-role').href = withToken('/?role=solver');
  $('summary-link').href = withToken('/summary');
  connect();
})();
