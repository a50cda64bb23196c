/* swarm-ctl live dashboard: plain JavaScript, no build step, no library, no network
 * access beyond the dashboard that served it.
 *
 * One WebSocket brings the scene, the chart history, the events and the snapshots. The
 * newest snapshot is kept; the map canvas is redrawn from it once per animation frame,
 * and only when something changed (no flicker, no work while nothing moves). The table
 * and the charts are refreshed a few times a second. Tests read window.dashboardState
 * instead of scraping the screen.
 */
(() => {
  'use strict';

  // -- constants ---------------------------------------------------------------------

  const TERMS = ['node', 'repulsion', 'obstacle', 'rotation', 'target', 'orientation'];
  const TERM_COLOURS = {
    node: '#66bb6a', repulsion: '#ef5350', obstacle: '#ff9800',
    rotation: '#ba68c8', target: '#42a5f5', orientation: '#f06292',
  };
  const SETPOINT_COLOUR = '#ffffff';
  const ROLE_COLOURS = { leader: '#ffca28', follower: '#4fc3f7', dropped: '#78909c' };
  const ARROW_PX_PER_M_S2 = 12;   // force arrows: screen pixels per m/s²
  const ARROW_PX_PER_M_S = 12;    // setpoint arrow: screen pixels per m/s
  const ARROW_MAX_PX = 180;
  const TRAIL_S = 60;             // trail length in flight seconds
  const TRAIL_BUDGET = 60000;     // trail points over all vehicles
  const TABLE_PERIOD_MS = 250;
  const CHART_PERIOD_MS = 500;
  const EVENTS_MAX = 300;
  const CHART_MAX = 20000;
  const STALE_MS = 3000;
  const ACTIONS = {
    hold: { title: 'Hold all vehicles?', text: 'Every vehicle stops and holds its position.', button: 'Hold all' },
    land: { title: 'Land all vehicles?', text: 'Every vehicle lands where it is now.', button: 'Land all' },
    rtl: { title: 'Return all vehicles to launch?', text: 'Every vehicle flies back to its launch point and lands.', button: 'RTL all' },
    abort: { title: 'Abort the flight?', text: "Every flying vehicle gets the mission's abort action; the flight ends.", button: 'Abort' },
  };

  const $ = (id) => document.getElementById(id);
  const finite = (x) => typeof x === 'number' && Number.isFinite(x);

  // -- state -------------------------------------------------------------------------

  /** What tests (and curious operators, in the console) may read. */
  const state = {
    connection: 'connecting',
    mission: null,
    mode: null,
    commandsAllowed: false,
    framesReceived: 0,
    lastFrameT: null,       // t_s of the newest snapshot
    lastFrameAt: null,      // performance.now() when it arrived
    fps: 0,
    phase: null,
    leaderId: null,
    vehicleCount: 0,
    positions: {},          // vehicle id → [x_m, y_m]
    nodeCount: 0,
    selected: null,
    arrows: {},             // term → [x, y] m/s² of the selected vehicle
    setpoint: null,         // [vx, vy] m/s of the selected vehicle
    eventsShown: 0,
    events: [],
    replay: null,
    lastAction: null,       // {action, status, body}
    chartPoints: 0,
    draws: 0,
    view: { cx: 0, cy: 0, scale: 2 },
    follow: false,
    backgroundLoaded: false,
    target: null,           // [x_m, y_m] of the flown leg's target now (null: unknown)
    targetDrawn: null,      // where the map last drew it
    drawnFrameT: null,      // t_s of the snapshot the map last drew
    otherLegsDrawn: [],     // the legs drawn faintly beside the flown one (0-based)
    leg: 0,                 // the leg flown, 0-based
    legCount: 1,
  };
  window.dashboardState = state;

  const token = takeToken();
  let scene = null;
  let frame = null;
  let background = null;
  let fitted = false;
  const trails = new Map();       // id → {x: [], y: [], t: []}
  const headings = new Map();     // id → radians
  const chart = { t: [], alpha: [], err: [], dist: [] };
  const receipts = [];
  let mapDirty = true;
  let tableDirty = false;
  let chartsDirty = true;
  let lastTable = 0;
  let lastCharts = 0;

  /** The token from ?token=, removed from the address bar (the page has its cookie). */
  function takeToken() {
    const params = new URLSearchParams(location.search);
    const value = params.get('token');
    if (value !== null) {
      params.delete('token');
      const query = params.toString();
      history.replaceState(null, '', location.pathname + (query ? '?' + query : '') + location.hash);
    }
    return value;
  }

  // -- formatting ----------------------------------------------------------------------

  const DASH = '–';
  const fmt = (x, digits = 1, unit = '') => (finite(x) ? x.toFixed(digits) + unit : DASH);
  const pct = (x) => (finite(x) ? (100 * x).toFixed(x < 0.1 ? 1 : 0) + '%' : DASH);
  const idText = (x) => (x === null || x === undefined ? DASH : String(x));

  function fmtDistance(m) {
    if (m >= 1000) return (m / 1000).toFixed(m >= 10000 ? 0 : 1) + ' km';
    if (m >= 1) return m.toFixed(0) + ' m';
    return (m * 100).toFixed(0) + ' cm';
  }

  function fmtTime(t) {
    if (!finite(t)) return DASH;
    const s = Math.max(0, t);
    const m = Math.floor(s / 60);
    const rest = (s - 60 * m).toFixed(1);
    return m > 0 ? `${m}:${rest.padStart(4, '0')}` : rest;
  }

  /** A 1-2-5 step close to x (grid, scale bar, chart ticks). */
  function niceStep(x) {
    const p = Math.pow(10, Math.floor(Math.log10(x)));
    const m = x / p;
    return (m < 1.5 ? 1 : m < 3.5 ? 2 : m < 7.5 ? 5 : 10) * p;
  }

  function fieldsText(e, skip) {
    return Object.keys(e)
      .filter((k) => !['type', 't_s', 'kind', ...skip].includes(k))
      .map((k) => `${k}=${typeof e[k] === 'object' && e[k] !== null ? JSON.stringify(e[k]) : e[k]}`)
      .join(' ');
  }

  /** One line per event kind, as an operator reads it. */
  function eventText(e) {
    const then = (x) => (x ? ` → ${x}` : '');
    switch (e.kind) {
      case 'phase': return `phase ${e.phase}` + (fieldsText(e, ['phase']) ? ` (${fieldsText(e, ['phase'])})` : '');
      case 'leader_change': return `leader ${idText(e.old)} → ${idText(e.new)} (${e.reason})`;
      case 'drop': return `vehicle ${e.vehicle} dropped: ${e.reason}${then(e.action)}`;
      case 'refusal': return (e.vehicle !== undefined && e.vehicle !== null ? `vehicle ${e.vehicle}: ` : '') + e.message;
      case 'formation': return `formation ${e.state}`;
      case 'preflight': return `vehicle ${e.vehicle}: ` + (e.ready ? 'READY' : `NOT READY: ${(e.problems || []).join('; ')}`)
        + ((e.notes || []).length ? ` (${e.notes.join('; ')})` : '');
      case 'info':
      case 'error': return String(e.message);
      case 'abort': return `abort: ${e.reason}${then(e.action)}`;
      case 'operator': return `operator: ${e.action} all${then(e.then)}` + (e.error ? ` (${e.error})` : '');
      case 'envelope': return envelopeText(e);
      case 'unknown_system': return `unknown system ${e.system_id} on ${e.link}, not flown (${e.messages} messages)`;
      case 'spoof_suspected': return `${whoText(e)} also speaks from ${e.address} (latched ${e.latched}): ignored (${e.messages} messages)`;
      case 'unsigned_rejected': return `${whoText(e)}: ${e.unsigned} unsigned, ${e.bad_signature} wrongly signed messages refused`;
      case 'foreign_ack': return `${whoText(e)} acknowledged command ${e.command} (result ${e.result}) sent by ${e.to.join('/')}, not us`;
      case 'implausible_position': return `${whoText(e)}: position jumped ${fmt(e.jump, 1, ' m')}, not used (${e.rejected} samples, ${e.accepted} jumps taken)`;
      case 'outcome': return `outcome ${e.name} (exit ${e.code}): ${e.summary}`;
      default: return fieldsText(e, []);
    }
  }

  function whoText(e) {
    return e.vehicle !== undefined && e.vehicle !== null ? `vehicle ${e.vehicle}` : `system ${e.system_id}`;
  }

  function envelopeText(e) {
    const who = e.other !== undefined ? `${e.vehicle}–${e.other}` : `vehicle ${e.vehicle}`;
    if (e.state === 'start') return `${e.what} ${who}: ${fmt(e.value, 2)} (limit ${fmt(e.limit, 2)})`;
    if (e.state === 'end') return `${e.what} ${who} ended after ${fmt(e.duration, 1, ' s')} (${e.count} periods)`;
    if (e.state === 'summary') {
      const n = e.vehicles ? Object.keys(e.vehicles).length : 0;
      return `${e.what} clipped on ${n} vehicle${n === 1 ? '' : 's'} (max excess ${fmt(e.max_excess, 2)})`;
    }
    return fieldsText(e, []);
  }

  // -- connection ----------------------------------------------------------------------

  let socket = null;
  let attempt = 0;
  let retryAt = 0;

  function connect() {
    const scheme = location.protocol === 'https:' ? 'wss://' : 'ws://';
    setConnection('connecting');
    // the cookie authenticates the handshake; the token (when the page has it) as well,
    // for browsers that keep no cookies
    const query = token ? '?token=' + encodeURIComponent(token) : '';
    socket = new WebSocket(scheme + location.host + '/ws' + query);
    socket.onopen = () => { attempt = 0; setConnection('live'); };
    socket.onmessage = (ev) => {
      let msg;
      try { msg = JSON.parse(ev.data); } catch (err) { return; }
      handle(msg);
    };
    socket.onclose = () => {
      socket = null;
      const delay = Math.min(10000, 500 * Math.pow(2, attempt));
      attempt += 1;
      retryAt = performance.now() + delay;
      setConnection('down');
      setTimeout(connect, delay);
    };
  }

  function send(msg) {
    if (socket && socket.readyState === WebSocket.OPEN) socket.send(JSON.stringify(msg));
  }

  function setConnection(kind) {
    state.connection = kind;
    connectionText();
  }

  /** The status bar's connection badge: connecting, live (fps), stale, down (retry in). */
  function connectionText() {
    const el = $('conn');
    let kind = state.connection;
    let text = kind === 'connecting' ? 'connecting…' : 'live';
    if (kind === 'down') {
      text = `disconnected · retry in ${Math.max(0, Math.ceil((retryAt - performance.now()) / 1000))} s`;
    }
    if (kind === 'live') {
      const age = state.lastFrameAt === null ? null : performance.now() - state.lastFrameAt;
      if (age !== null && age > STALE_MS) {
        kind = 'stale';
        text = `live · no data for ${Math.round(age / 1000)} s`;
      } else if (state.framesReceived > 0) {
        text = `live · ${state.fps.toFixed(0)} fps`;
      }
    }
    el.className = 'conn conn-' + kind;
    el.textContent = text;
  }

  function handle(msg) {
    switch (msg.type) {
      case 'scene': onScene(msg); break;
      case 'history': onHistory(msg); break;
      case 'snapshot': onSnapshot(msg); break;
      case 'event': onEvent(msg); break;
      case 'replay': onReplay(msg); break;
      default: break;
    }
  }

  // -- messages --------------------------------------------------------------------------

  function onScene(s) {
    scene = s;
    state.mission = s.mission;
    state.mode = s.mode;
    state.commandsAllowed = !!s.commands_allowed;
    $('mission').textContent = s.mission + (s.mode && s.mode !== 'fly' ? ` · ${s.mode}` : '');
    document.title = `${s.mission} · swarm-ctl`;
    $('actions').hidden = !state.commandsAllowed;
    clearEvents();  // the server sends its backlog after the scene, again on reconnect
    background = null;
    state.backgroundLoaded = false;
    if (s.background && s.background.url) {
      const img = new Image();
      img.onload = () => { background = img; state.backgroundLoaded = true; mapDirty = true; };
      img.src = s.background.url;
    }
    if (!fitted) fit();
    mapDirty = true;
  }

  function onHistory(h) {
    chart.t = h.t_s.slice();
    chart.alpha = h.alpha_rad.slice();
    chart.err = h.formation_error_m.slice();
    chart.dist = h.distance_to_target_m.slice();
    state.chartPoints = chart.t.length;
    chartsDirty = true;
  }

  function onSnapshot(f) {
    const now = performance.now();
    if (frame && finite(frame.t_s) && finite(f.t_s) && f.t_s < frame.t_s - 0.5) rewind(f.t_s);
    frame = f;
    state.framesReceived += 1;
    state.lastFrameT = f.t_s;
    state.lastFrameAt = now;
    receipts.push(now);
    while (receipts.length > 1 && now - receipts[0] > 2000) receipts.shift();
    state.fps = receipts.length > 1 ? (1000 * (receipts.length - 1)) / (now - receipts[0]) : 0;
    state.phase = f.phase;
    state.leaderId = f.leader_id;
    state.vehicleCount = f.vehicles.length;
    state.nodeCount = f.nodes_m.length;
    state.leg = Number.isInteger(f.leg) ? f.leg : 0;
    state.legCount = Number.isInteger(f.leg_count) ? f.leg_count : 1;
    const live = liveTarget();
    state.target = live ? [live.x, live.y] : null;
    const positions = {};
    for (const v of f.vehicles) {
      if (finite(v.x_m) && finite(v.y_m)) {
        positions[v.vehicle_id] = [v.x_m, v.y_m];
        addTrail(v, f.t_s, f.vehicles.length);
      }
      if (finite(v.vx_m_s) && finite(v.vy_m_s) && Math.hypot(v.vx_m_s, v.vy_m_s) > 0.3) {
        headings.set(v.vehicle_id, Math.atan2(v.vy_m_s, v.vx_m_s));
      }
    }
    state.positions = positions;
    addChartPoint(f);
    updateStatus(f);
    updateSelection();
    if (state.follow) centreOnSwarm();
    if (!fitted && Object.keys(positions).length > 0) { fit(); fitted = true; }
    mapDirty = true;
    tableDirty = true;
    chartsDirty = true;
  }

  /** Time went backwards (a replay seeking back): trails and charts restart there. */
  function rewind(t) {
    trails.clear();
    let keep = chart.t.length;
    while (keep > 0 && !(chart.t[keep - 1] <= t)) keep -= 1;
    for (const key of Object.keys(chart)) chart[key].length = keep;
  }

  function addTrail(v, t, n) {
    let trail = trails.get(v.vehicle_id);
    if (!trail) { trail = { x: [], y: [], t: [] }; trails.set(v.vehicle_id, trail); }
    const last = trail.x.length - 1;
    if (last >= 0 && Math.hypot(v.x_m - trail.x[last], v.y_m - trail.y[last]) < 0.05) return;
    trail.x.push(v.x_m);
    trail.y.push(v.y_m);
    trail.t.push(t);
    // drop what is older than TRAIL_S or beyond this vehicle's share of the budget, in
    // batches (a splice per frame per vehicle would cost more than the drawing)
    const cap = Math.max(30, Math.floor(TRAIL_BUDGET / Math.max(1, n)));
    let cut = Math.max(0, trail.x.length - cap);
    if (finite(t)) while (cut < trail.t.length - 1 && trail.t[cut] < t - TRAIL_S) cut += 1;
    if (cut > 16) { trail.x.splice(0, cut); trail.y.splice(0, cut); trail.t.splice(0, cut); }
  }

  function addChartPoint(f) {
    if (!finite(f.t_s)) return;
    const n = chart.t.length;
    if (n > 0 && !(f.t_s > chart.t[n - 1])) return;
    chart.t.push(f.t_s);
    chart.alpha.push(f.alpha_rad);
    chart.err.push(f.formation_error_m);
    chart.dist.push(f.distance_to_target_m);
    if (chart.t.length > CHART_MAX) {
      for (const key of Object.keys(chart)) chart[key] = chart[key].filter((_, i) => i % 2 === 0);
    }
    state.chartPoints = chart.t.length;
  }

  function onEvent(e) {
    if (e.kind === 'seek') {  // a replay jumped: its events up to here follow again
      clearEvents();
      trails.clear();
      for (const key of Object.keys(chart)) chart[key] = [];
      state.chartPoints = 0;
      chartsDirty = true;
      mapDirty = true;
    }
    state.events.push(e);
    if (state.events.length > EVENTS_MAX) state.events.shift();
    const li = document.createElement('li');
    li.className = 'ev-' + String(e.kind).replace(/[^A-Za-z0-9_-]/g, '');
    li.dataset.testid = 'event';
    li.dataset.kind = e.kind;
    const time = document.createElement('time');
    time.textContent = fmtTime(e.t_s);
    const kind = document.createElement('span');
    kind.className = 'kind';
    kind.textContent = String(e.kind).replace('_', ' ');
    const text = document.createElement('span');
    text.className = 'text';
    text.textContent = eventText(e);
    li.append(time, kind, text);
    const list = $('events');
    list.prepend(li);
    while (list.children.length > EVENTS_MAX) list.lastElementChild.remove();
    state.eventsShown = list.children.length;
    $('event-count').textContent = `(${state.events.length})`;
  }

  function clearEvents() {
    state.events = [];
    state.eventsShown = 0;
    $('events').replaceChildren();
    $('event-count').textContent = '';
  }

  // -- status bar, selection, replay -------------------------------------------------------

  function updateStatus(f) {
    const phase = $('phase');
    phase.textContent = f.phase;
    phase.className = 'phase phase-' + String(f.phase).replace(/[^a-z]/g, '');
    $('time').textContent = fmt(f.t_s, 1, ' s');
    $('leader').textContent = idText(f.leader_id);
    $('ferr').textContent = fmt(f.formation_error_m, 2, ' m');
    $('dist').textContent = fmt(f.distance_to_target_m, 1, ' m');
    $('leg-field').hidden = state.legCount <= 1;
    $('leg').textContent = `${state.leg + 1}/${state.legCount}`;
    $('alpha').textContent = finite(f.alpha_rad) ? ((f.alpha_rad * 180) / Math.PI).toFixed(1) + '°' : DASH;
    $('message').textContent = f.message || '';
  }

  function vehicleById(id) {
    if (!frame || id === null) return null;
    return frame.vehicles.find((v) => v.vehicle_id === id) || null;
  }

  function select(id) {
    state.selected = id;
    updateSelection();
    tableDirty = true;
    mapDirty = true;
  }

  function updateSelection() {
    const v = vehicleById(state.selected);
    const panel = $('selected');
    if (!v) {
      state.arrows = {};
      state.setpoint = null;
      panel.hidden = state.selected === null;
      if (state.selected !== null) $('selected-title').textContent = `Vehicle ${state.selected} (not in the snapshot)`;
      return;
    }
    state.arrows = Object.assign({}, v.forces_m_s2);
    state.setpoint = v.setpoint_m_s;
    panel.hidden = false;
    $('selected-title').textContent = `Vehicle ${v.vehicle_id} · ${v.role}`;
    $('selected-info').textContent = `${v.mode} · ${fmt(v.speed_m_s, 1, ' m/s')} · alt ${fmt(v.alt_m, 1, ' m')}`;
    const rows = [];
    for (const term of TERMS) {
      const a = v.forces_m_s2[term];
      rows.push(legendRow(term, TERM_COLOURS[term], a ? fmt(Math.hypot(a[0] || 0, a[1] || 0), 2, ' m/s²') : DASH));
    }
    const sp = v.setpoint_m_s;
    rows.push(legendRow('setpoint', SETPOINT_COLOUR, fmt(Math.hypot(sp[0] || 0, sp[1] || 0), 2, ' m/s')));
    $('legend-rows').replaceChildren(...rows);
    $('arrow-scale').textContent = `${ARROW_PX_PER_M_S2} px per m/s² (forces), ${ARROW_PX_PER_M_S} px per m/s (setpoint); capped at ${ARROW_MAX_PX} px`;
  }

  function legendRow(name, colour, value) {
    const tr = document.createElement('tr');
    tr.dataset.testid = 'legend-' + name;
    const label = document.createElement('td');
    const swatch = document.createElement('span');
    swatch.className = 'swatch';
    swatch.style.background = colour;
    label.append(swatch, document.createTextNode(name));
    const cell = document.createElement('td');
    cell.className = 'value';
    cell.textContent = value;
    tr.append(label, cell);
    return tr;
  }

  let seeking = false;

  function onReplay(r) {
    state.replay = r;
    $('replay').hidden = false;
    const seek = $('replay-seek');
    if (!seeking) {
      seek.max = String(finite(r.duration_s) ? r.duration_s : 0);
      seek.value = String(finite(r.t_s) ? r.t_s : 0);
    }
    $('replay-time').textContent = `${fmtTime(r.t_s)} / ${fmtTime(r.duration_s)}`;
    $('replay-toggle').textContent = r.paused ? 'Play' : 'Pause';
    const speed = $('replay-speed');
    if (document.activeElement !== speed && finite(r.speed)) {
      const option = Array.from(speed.options).find((o) => Number(o.value) === r.speed);
      if (option) speed.value = option.value;
    }
  }

  function setupReplay() {
    const seek = $('replay-seek');
    seek.addEventListener('pointerdown', () => { seeking = true; });
    seek.addEventListener('input', () => {
      seeking = true;
      const r = state.replay;
      $('replay-time').textContent = `${fmtTime(Number(seek.value))} / ${fmtTime(r ? r.duration_s : null)}`;
    });
    seek.addEventListener('change', () => {
      send({ type: 'seek', t_s: Number(seek.value) });
      seeking = false;
    });
    $('replay-toggle').addEventListener('click', () => {
      send({ type: state.replay && state.replay.paused ? 'resume' : 'pause' });
    });
    $('replay-speed').addEventListener('change', (e) => {
      send({ type: 'speed', speed: Number(e.target.value) });
    });
  }

  // -- operator actions -------------------------------------------------------------------

  let pendingAction = null;

  function setupActions() {
    const dialog = $('confirm');
    for (const button of document.querySelectorAll('[data-action]')) {
      button.addEventListener('click', () => {
        const action = button.dataset.action;
        pendingAction = action;
        $('confirm-title').textContent = ACTIONS[action].title;
        $('confirm-text').textContent = ACTIONS[action].text;
        $('confirm-ok').textContent = ACTIONS[action].button;
        dialog.showModal();
      });
    }
    $('confirm-cancel').addEventListener('click', () => { pendingAction = null; dialog.close(); });
    $('confirm-ok').addEventListener('click', () => {
      const action = pendingAction;
      pendingAction = null;
      dialog.close();
      if (action) postAction(action);
    });
    dialog.addEventListener('close', () => { pendingAction = null; });
  }

  function showResult(text, ok) {
    const el = $('action-result');
    el.textContent = text;
    el.className = 'result ' + (ok ? 'ok' : 'error');
  }

  async function postAction(action) {
    showResult(`${action}: sending…`, true);
    const headers = { 'Content-Type': 'application/json' };
    if (token) headers['X-Swarm-Token'] = token;
    try {
      const response = await fetch('/api/action', {
        method: 'POST', headers, body: JSON.stringify({ action }),
        credentials: 'same-origin', cache: 'no-store',
      });
      let body = {};
      try { body = await response.json(); } catch (err) { body = {}; }
      state.lastAction = { action, status: response.status, body };
      if (response.ok && body.ok) showResult(`${action}: ${body.result}`, true);
      else showResult(`${action} refused (${response.status}): ${body.error || response.statusText}`, false);
    } catch (err) {
      state.lastAction = { action, status: 0, body: { error: String(err) } };
      showResult(`${action} failed: ${err}`, false);
    }
  }

  // -- vehicle table ------------------------------------------------------------------------

  const rows = new Map();  // id → {tr, cells}

  function linkText(v) {
    const rtt = finite(v.rtt_s) ? ` · ${(v.rtt_s * 1000).toFixed(0)} ms` : '';
    if (v.link_ok) return 'ok' + rtt;
    return finite(v.link_age_s) ? `lost ${v.link_age_s.toFixed(1)} s` : 'never heard';
  }

  function renderTable() {
    const body = $('vehicle-rows');
    const seen = new Set();
    frame.vehicles.forEach((v, i) => {
      seen.add(v.vehicle_id);
      let row = rows.get(v.vehicle_id);
      if (!row) row = newRow(v.vehicle_id);
      const sp = v.setpoint_m_s;
      const values = [
        String(v.vehicle_id), v.role, v.mode,
        (v.armed ? 'yes' : 'no') + (v.landed_state && v.landed_state !== 'unknown' ? ` · ${v.landed_state}` : ''),
        linkText(v),
        pct(v.loss_fraction), fmt(v.speed_m_s, 1, ' m/s'), fmt(v.alt_m, 1, ' m'),
        pct(v.battery_fraction),
        finite(sp[0]) && finite(sp[1]) ? `${sp[0].toFixed(1)}, ${sp[1].toFixed(1)}` : DASH,
        v.drop_reason || '',
      ];
      values.forEach((text, k) => { if (row.cells[k].textContent !== text) row.cells[k].textContent = text; });
      row.cells[4].className = v.link_ok ? '' : 'bad';
      row.cells[5].className = finite(v.loss_fraction) && v.loss_fraction > 0.1 ? 'warn' : '';
      const battery = v.battery_fraction;
      row.cells[8].className = finite(battery) ? (battery < 0.15 ? 'bad' : battery < 0.3 ? 'warn' : '') : '';
      row.cells[10].className = v.drop_reason ? 'warn' : '';
      row.tr.className = `role-${v.role}` + (v.vehicle_id === state.selected ? ' selected' : '');
      if (body.children[i] !== row.tr) body.insertBefore(row.tr, body.children[i] || null);
    });
    for (const [id, row] of rows) {
      if (!seen.has(id)) { row.tr.remove(); rows.delete(id); }
    }
  }

  function newRow(id) {
    const tr = document.createElement('tr');
    tr.dataset.testid = 'vehicle-row';
    tr.dataset.vehicleId = String(id);
    const cells = [];
    for (let k = 0; k < 11; k += 1) {
      const td = document.createElement('td');
      cells.push(td);
      tr.append(td);
    }
    tr.addEventListener('click', () => select(state.selected === id ? null : id));
    const row = { tr, cells };
    rows.set(id, row);
    return row;
  }

  // -- the map ---------------------------------------------------------------------------------

  const map = $('map');
  const ctx = map.getContext('2d');
  let W = 0;
  let H = 0;
  const view = state.view;

  const sx = (x) => W / 2 + (x - view.cx) * view.scale;
  const sy = (y) => H / 2 - (y - view.cy) * view.scale;
  const wx = (px) => view.cx + (px - W / 2) / view.scale;
  const wy = (py) => view.cy - (py - H / 2) / view.scale;

  /** Size a canvas's backing store to its CSS box at the device pixel ratio. */
  function sizeCanvas(canvas, context) {
    const dpr = window.devicePixelRatio || 1;
    const w = Math.max(1, canvas.clientWidth);
    const h = Math.max(1, canvas.clientHeight);
    const bw = Math.round(w * dpr);
    const bh = Math.round(h * dpr);
    if (canvas.width !== bw || canvas.height !== bh) { canvas.width = bw; canvas.height = bh; }
    context.setTransform(dpr, 0, 0, dpr, 0, 0);
    return [w, h];
  }

  /** Points the fit should show: vehicles, nodes, target (or the scene without vehicles). */
  function fitPoints() {
    const pts = [];
    if (frame) {
      for (const v of frame.vehicles) if (finite(v.x_m) && finite(v.y_m)) pts.push([v.x_m, v.y_m]);
      for (const n of frame.nodes_m) if (finite(n[0]) && finite(n[1])) pts.push(n);
    }
    if (scene) {
      const live = liveTarget();
      const targets = sceneTargets();
      if (live) targets.push({ x: live.x, y: live.y, r: live.r || 0 });
      for (const t of targets) pts.push([t.x - t.r, t.y - t.r], [t.x + t.r, t.y + t.r]);
      if (pts.length <= 2) {
        pts.push([0, 0]);
        for (const o of scene.obstacles) {
          if (o.circle) pts.push(o.circle.center_m);
          else for (const p of o.polyline.points_m) pts.push(p);
        }
      }
    }
    return pts;
  }

  function fit() {
    const pts = fitPoints();
    if (pts.length === 0) return;
    [W, H] = sizeCanvas(map, ctx);
    let [x0, y0, x1, y1] = [Infinity, Infinity, -Infinity, -Infinity];
    for (const [x, y] of pts) { x0 = Math.min(x0, x); x1 = Math.max(x1, x); y0 = Math.min(y0, y); y1 = Math.max(y1, y); }
    const w = Math.max(x1 - x0, 20);
    const h = Math.max(y1 - y0, 20);
    view.scale = Math.min(W / (w * 1.2), H / (h * 1.2));
    view.cx = (x0 + x1) / 2;
    view.cy = (y0 + y1) / 2;
    mapDirty = true;
  }

  function centreOnSwarm() {
    if (!frame) return;
    let n = 0; let x = 0; let y = 0;
    for (const v of frame.vehicles) {
      if (v.role !== 'dropped' && finite(v.x_m) && finite(v.y_m)) { x += v.x_m; y += v.y_m; n += 1; }
    }
    if (n > 0) { view.cx = x / n; view.cy = y / n; mapDirty = true; }
  }

  function drawMap() {
    [W, H] = sizeCanvas(map, ctx);
    ctx.fillStyle = '#0b0f14';
    ctx.fillRect(0, 0, W, H);
    if (background && scene && scene.background) drawBackground();
    drawGrid();
    if (scene) {
      drawGeofence();
      drawObstacles();
      const live = liveTarget();
      drawLegs(live);
      if (live) {
        drawApproach(live);
        drawTarget(live);
      }
      state.targetDrawn = live ? [live.x, live.y] : null;
      state.drawnFrameT = frame ? frame.t_s : null;
    }
    if (frame) {
      drawNodes();
      drawTrails();
      drawVehicles();
      drawForces();
    }
    drawScaleBar();
    drawNorth();
    state.draws += 1;
  }

  function drawBackground() {
    const [x0, y0] = scene.background.corner_sw_m;
    const [x1, y1] = scene.background.corner_ne_m;
    ctx.globalAlpha = 0.55;
    ctx.drawImage(background, sx(x0), sy(y1), (x1 - x0) * view.scale, (y1 - y0) * view.scale);
    ctx.globalAlpha = 1;
  }

  function drawGrid() {
    const step = niceStep(90 / view.scale);
    const [xa, xb, ya, yb] = [wx(0), wx(W), wy(H), wy(0)];
    ctx.lineWidth = 1;
    ctx.font = '11px system-ui, sans-serif';
    ctx.fillStyle = '#5c6b7a';
    for (let x = Math.ceil(xa / step) * step; x <= xb; x += step) {
      const px = Math.round(sx(x)) + 0.5;
      ctx.strokeStyle = Math.abs(x) < step / 2 ? '#33414f' : '#18212b';
      line(px, 0, px, H);
      ctx.fillText(fmtGrid(x), px + 3, H - 4);
    }
    for (let y = Math.ceil(ya / step) * step; y <= yb; y += step) {
      const py = Math.round(sy(y)) + 0.5;
      ctx.strokeStyle = Math.abs(y) < step / 2 ? '#33414f' : '#18212b';
      line(0, py, W, py);
      ctx.fillText(fmtGrid(y), 4, py - 3);
    }
    // home
    ctx.strokeStyle = '#90a4ae';
    ctx.strokeRect(sx(0) - 4, sy(0) - 4, 8, 8);
    ctx.fillStyle = '#90a4ae';
    ctx.fillText('home', sx(0) + 7, sy(0) + 12);
  }

  function fmtGrid(v) {
    const r = Math.round(v * 1000) / 1000;
    return Math.abs(r) >= 1000 ? (r / 1000).toFixed(1) + ' km' : r + ' m';
  }

  function line(x0, y0, x1, y1) {
    ctx.beginPath();
    ctx.moveTo(x0, y0);
    ctx.lineTo(x1, y1);
    ctx.stroke();
  }

  function circle(x, y, r) {
    ctx.beginPath();
    ctx.arc(sx(x), sy(y), Math.max(0, r * view.scale), 0, 2 * Math.PI);
  }

  function drawGeofence() {
    const poly = scene.geofence && scene.geofence.polygon_m;
    if (!poly || poly.length < 3) return;
    ctx.strokeStyle = '#ffb300';
    ctx.lineWidth = 2;
    ctx.setLineDash([10, 6]);
    ctx.beginPath();
    poly.forEach(([x, y], i) => (i ? ctx.lineTo(sx(x), sy(y)) : ctx.moveTo(sx(x), sy(y))));
    ctx.closePath();
    ctx.stroke();
    ctx.setLineDash([]);
  }

  function drawObstacles() {
    ctx.strokeStyle = '#ff5252';
    ctx.fillStyle = 'rgba(255, 82, 82, 0.22)';
    for (const o of scene.obstacles) {
      if (o.circle) {
        ctx.lineWidth = 2;
        circle(o.circle.center_m[0], o.circle.center_m[1], o.circle.radius_m);
        ctx.fill();
        ctx.stroke();
      } else if (o.polyline) {
        ctx.lineWidth = Math.max(3, 0.5 * view.scale);
        ctx.lineCap = 'round';
        ctx.beginPath();
        o.polyline.points_m.forEach(([x, y], i) => (i ? ctx.lineTo(sx(x), sy(y)) : ctx.moveTo(sx(x), sy(y))));
        ctx.stroke();
        ctx.lineCap = 'butt';
      }
    }
  }

  /** The scene's legs (a scene older than legs: its one target). */
  function sceneLegs() {
    if (!scene) return [];
    if (Array.isArray(scene.legs) && scene.legs.length > 0) return scene.legs;
    return [{ target_m: scene.target_m, approach_angle_rad: scene.approach_angle_rad,
      reach_radius_m: scene.reach_radius_m, motion: 'fixed', velocity_m_s: null, track_m: [] }];
  }

  /** Every leg's target where it starts, with its reach radius (the fit shows them). */
  function sceneTargets() {
    const out = [];
    for (const leg of sceneLegs()) {
      const p = leg.target_m;
      if (p && finite(p[0]) && finite(p[1])) out.push({ x: p[0], y: p[1], r: leg.reach_radius_m || 0 });
    }
    return out;
  }

  /** The flown leg's target now: the snapshot's (it moves), else where the leg starts it. */
  function liveTarget() {
    const legs = sceneLegs();
    const k = Math.min(Math.max(state.leg, 0), Math.max(legs.length - 1, 0));
    const leg = legs[k];
    if (!leg) return null;
    let p = frame && Array.isArray(frame.target_m) ? frame.target_m : null;
    if (!(p && finite(p[0]) && finite(p[1]))) {
      // an older publisher sends no live target; a followed one not heard yet is unknown
      if (frame && Array.isArray(frame.target_m) && leg.motion === 'follow') return null;
      p = leg.target_m;
    }
    if (!(p && finite(p[0]) && finite(p[1]))) return null;
    const v = frame && Array.isArray(frame.target_velocity_m_s) ? frame.target_velocity_m_s : [0, 0];
    return { x: p[0], y: p[1], vx: finite(v[0]) ? v[0] : 0, vy: finite(v[1]) ? v[1] : 0,
      beta: leg.approach_angle_rad, r: leg.reach_radius_m, leg: k, moving: leg.motion !== 'fixed', track: leg.track_m || [] };
  }

  /** The other legs faintly (the ones to come numbered), the flown leg's track. */
  function drawLegs(live) {
    const legs = sceneLegs();
    const current = live ? live.leg : state.leg;
    const others = [];
    ctx.font = '12px system-ui, sans-serif';
    for (let k = 0; k < legs.length; k++) {
      const leg = legs[k];
      const track = (leg.track_m || []).filter((p) => finite(p[0]) && finite(p[1]));
      const done = k < current;
      if (track.length > 1) {
        ctx.strokeStyle = k === current ? 'rgba(240, 98, 146, 0.45)' : 'rgba(240, 98, 146, 0.15)';
        ctx.lineWidth = 1.5;
        ctx.setLineDash([3, 5]);
        ctx.beginPath();
        ctx.moveTo(sx(track[0][0]), sy(track[0][1]));
        for (const p of track.slice(1)) ctx.lineTo(sx(p[0]), sy(p[1]));
        ctx.stroke();
        ctx.setLineDash([]);
      }
      const p = leg.target_m;
      if (k === current || !p || !finite(p[0]) || !finite(p[1])) continue;
      ctx.strokeStyle = done ? 'rgba(240, 98, 146, 0.15)' : 'rgba(240, 98, 146, 0.4)';
      ctx.lineWidth = 1;
      ctx.setLineDash([5, 4]);
      circle(p[0], p[1], leg.reach_radius_m);
      ctx.stroke();
      ctx.setLineDash([]);
      const px = sx(p[0]);
      const py = sy(p[1]);
      line(px - 6, py, px + 6, py);
      line(px, py - 6, px, py + 6);
      ctx.fillStyle = ctx.strokeStyle;
      ctx.fillText(`${k + 1}`, px + 7, py - 6);
      others.push(k);
    }
    state.otherLegsDrawn = others;
  }

  /** The approach line: the leader comes in along β through the target. */
  function drawApproach(t) {
    const [tx, ty] = [t.x, t.y];
    const beta = t.beta;
    const ax = Math.cos(beta);
    const ay = Math.sin(beta);
    const far = (4 * Math.max(W, H)) / view.scale;
    ctx.strokeStyle = 'rgba(176, 190, 197, 0.55)';
    ctx.lineWidth = 1.5;
    ctx.setLineDash([8, 6]);
    line(sx(tx - ax * far), sy(ty - ay * far), sx(tx), sy(ty));
    ctx.setLineDash([2, 6]);
    line(sx(tx), sy(ty), sx(tx + ax * far), sy(ty + ay * far));
    ctx.setLineDash([]);
    const back = Math.max(t.r * view.scale + 30, 60);
    arrow(sx(tx) - ax * back, sy(ty) + ay * back, ax * (back - 6), -ay * (back - 6), 'rgba(176, 190, 197, 0.9)', 2);
    ctx.fillStyle = '#b0bec5';
    ctx.font = '12px system-ui, sans-serif';
    ctx.fillText(`β ${((beta * 180) / Math.PI).toFixed(0)}°`, sx(tx) - ax * back + 6, sy(ty) + ay * back - 6);
  }

  /** The flown leg's target where it is now, its velocity as an arrow when it moves. */
  function drawTarget(t) {
    const [tx, ty] = [t.x, t.y];
    ctx.strokeStyle = '#f06292';
    ctx.fillStyle = 'rgba(240, 98, 146, 0.08)';
    ctx.lineWidth = 1.5;
    ctx.setLineDash([5, 4]);
    circle(tx, ty, t.r);
    ctx.fill();
    ctx.stroke();
    ctx.setLineDash([]);
    const px = sx(tx);
    const py = sy(ty);
    ctx.lineWidth = 2;
    line(px - 9, py, px + 9, py);
    line(px, py - 9, px, py + 9);
    if (Math.hypot(t.vx, t.vy) > 0.05) {
      arrow(px, py, t.vx * ARROW_PX_PER_M_S, -t.vy * ARROW_PX_PER_M_S, '#f06292', 2);
    }
    ctx.fillStyle = '#f06292';
    ctx.font = '12px system-ui, sans-serif';
    const legs = sceneLegs().length;
    ctx.fillText(legs > 1 ? `target ${t.leg + 1}` : 'target', px + 8, py - 8);
  }

  /** The virtual nodes as the paper draws them: circles of the active radius d/2. */
  function drawNodes() {
    const nodes = frame.nodes_m.filter((n) => finite(n[0]) && finite(n[1]));
    if (nodes.length === 0 || !scene) return;
    const r = scene.active_radius_m;
    ctx.strokeStyle = 'rgba(129, 199, 132, 0.35)';
    ctx.lineWidth = 1;
    ctx.beginPath();
    nodes.forEach(([x, y], i) => (i ? ctx.lineTo(sx(x), sy(y)) : ctx.moveTo(sx(x), sy(y))));
    ctx.stroke();
    ctx.strokeStyle = 'rgba(129, 199, 132, 0.85)';
    ctx.fillStyle = 'rgba(129, 199, 132, 0.07)';
    ctx.setLineDash([4, 4]);
    for (const [x, y] of nodes) {
      circle(x, y, r);
      ctx.fill();
      ctx.stroke();
    }
    ctx.setLineDash([]);
    ctx.fillStyle = 'rgba(129, 199, 132, 0.9)';
    ctx.font = '11px system-ui, sans-serif';
    nodes.forEach(([x, y], i) => {
      ctx.fillRect(sx(x) - 1.5, sy(y) - 1.5, 3, 3);
      if (r * view.scale > 14) ctx.fillText(String(i), sx(x) + 4, sy(y) + 12);
    });
  }

  function drawTrails() {
    const chunks = 6;
    ctx.lineWidth = 1.5;
    for (const v of frame.vehicles) {
      const trail = trails.get(v.vehicle_id);
      if (!trail || trail.x.length < 2) continue;
      ctx.strokeStyle = ROLE_COLOURS[v.role] || ROLE_COLOURS.follower;
      const n = trail.x.length;
      for (let c = 0; c < chunks; c += 1) {
        const a = Math.floor((c * (n - 1)) / chunks);
        const b = Math.floor(((c + 1) * (n - 1)) / chunks);
        if (b <= a) continue;
        ctx.globalAlpha = 0.06 + (0.6 * (c + 1)) / chunks;
        ctx.beginPath();
        ctx.moveTo(sx(trail.x[a]), sy(trail.y[a]));
        for (let k = a + 1; k <= b; k += 1) ctx.lineTo(sx(trail.x[k]), sy(trail.y[k]));
        ctx.stroke();
      }
    }
    ctx.globalAlpha = 1;
  }

  function drawVehicles() {
    const labels = frame.vehicles.length <= 60 || view.scale > 4;
    const safety = scene ? scene.safety_radius_m * view.scale : 0;
    ctx.font = '12px system-ui, sans-serif';
    for (const v of frame.vehicles) {
      if (!finite(v.x_m) || !finite(v.y_m)) continue;
      const px = sx(v.x_m);
      const py = sy(v.y_m);
      if (px < -40 || py < -40 || px > W + 40 || py > H + 40) continue;
      const colour = ROLE_COLOURS[v.role] || ROLE_COLOURS.follower;
      if (safety >= 5) {
        ctx.strokeStyle = 'rgba(255, 255, 255, 0.12)';
        ctx.lineWidth = 1;
        ctx.beginPath();
        ctx.arc(px, py, safety, 0, 2 * Math.PI);
        ctx.stroke();
      }
      const h = headings.has(v.vehicle_id) ? headings.get(v.vehicle_id) : Math.PI / 2;
      ctx.beginPath();
      ctx.moveTo(px + 12 * Math.cos(h), py - 12 * Math.sin(h));
      ctx.lineTo(px + 8 * Math.cos(h + 2.5), py - 8 * Math.sin(h + 2.5));
      ctx.lineTo(px + 3 * Math.cos(h + Math.PI), py - 3 * Math.sin(h + Math.PI));
      ctx.lineTo(px + 8 * Math.cos(h - 2.5), py - 8 * Math.sin(h - 2.5));
      ctx.closePath();
      ctx.fillStyle = v.role === 'dropped' ? 'rgba(120, 144, 156, 0.5)' : colour;
      ctx.fill();
      ctx.lineWidth = v.link_ok ? 1 : 2.5;
      ctx.strokeStyle = v.link_ok ? '#0b0f14' : '#ff1744';
      ctx.stroke();
      if (v.role === 'leader') ring(px, py, 16, ROLE_COLOURS.leader, 2);
      if (v.vehicle_id === state.selected) ring(px, py, 21, '#ffffff', 2);
      if (labels) {
        ctx.fillStyle = v.link_ok ? '#e8edf2' : '#ff8a80';
        ctx.fillText(String(v.vehicle_id) + (v.role === 'leader' ? ' ★' : ''), px + 12, py - 10);
      }
    }
  }

  function ring(x, y, r, colour, width) {
    ctx.strokeStyle = colour;
    ctx.lineWidth = width;
    ctx.beginPath();
    ctx.arc(x, y, r, 0, 2 * Math.PI);
    ctx.stroke();
  }

  /** The selected vehicle's force-field terms and its velocity setpoint. */
  function drawForces() {
    const v = vehicleById(state.selected);
    if (!v || !finite(v.x_m) || !finite(v.y_m)) return;
    const px = sx(v.x_m);
    const py = sy(v.y_m);
    for (const term of TERMS) {
      const a = v.forces_m_s2[term];
      if (a && finite(a[0]) && finite(a[1])) {
        arrow(px, py, a[0] * ARROW_PX_PER_M_S2, -a[1] * ARROW_PX_PER_M_S2, TERM_COLOURS[term], 3);
      }
    }
    const sp = v.setpoint_m_s;
    if (finite(sp[0]) && finite(sp[1])) {
      ctx.setLineDash([6, 4]);
      arrow(px, py, sp[0] * ARROW_PX_PER_M_S, -sp[1] * ARROW_PX_PER_M_S, SETPOINT_COLOUR, 2);
      ctx.setLineDash([]);
    }
  }

  /** An arrow from (x, y) by (dx, dy) screen pixels, capped at ARROW_MAX_PX. */
  function arrow(x, y, dx, dy, colour, width) {
    let len = Math.hypot(dx, dy);
    if (len < 1) return;
    if (len > ARROW_MAX_PX) { dx *= ARROW_MAX_PX / len; dy *= ARROW_MAX_PX / len; len = ARROW_MAX_PX; }
    const ux = dx / len;
    const uy = dy / len;
    const head = Math.min(10, len / 2);
    ctx.strokeStyle = colour;
    ctx.fillStyle = colour;
    ctx.lineWidth = width;
    line(x, y, x + dx - ux * head * 0.6, y + dy - uy * head * 0.6);
    ctx.beginPath();
    ctx.moveTo(x + dx, y + dy);
    ctx.lineTo(x + dx - ux * head - uy * head * 0.5, y + dy - uy * head + ux * head * 0.5);
    ctx.lineTo(x + dx - ux * head + uy * head * 0.5, y + dy - uy * head - ux * head * 0.5);
    ctx.closePath();
    ctx.fill();
  }

  function drawScaleBar() {
    const metres = niceStep(120 / view.scale);
    const px = metres * view.scale;
    const x = 16;
    const y = H - 26;
    ctx.strokeStyle = '#e8edf2';
    ctx.lineWidth = 2;
    line(x, y, x + px, y);
    line(x, y - 5, x, y + 5);
    line(x + px, y - 5, x + px, y + 5);
    ctx.fillStyle = '#e8edf2';
    ctx.font = '12px system-ui, sans-serif';
    ctx.fillText(fmtDistance(metres), x + px / 2 - 14, y - 8);
  }

  function drawNorth() {
    const x = W - 34;
    const y = 58;
    ctx.fillStyle = '#e8edf2';
    ctx.beginPath();
    ctx.moveTo(x, y - 22);
    ctx.lineTo(x + 8, y + 4);
    ctx.lineTo(x, y - 2);
    ctx.lineTo(x - 8, y + 4);
    ctx.closePath();
    ctx.fill();
    ctx.font = 'bold 14px system-ui, sans-serif';
    ctx.fillText('N', x - 5, y + 20);
  }

  function setupMap() {
    let press = null;
    map.addEventListener('pointerdown', (e) => {
      press = { x: e.clientX, y: e.clientY, cx: view.cx, cy: view.cy, moved: false };
      map.setPointerCapture(e.pointerId);
    });
    map.addEventListener('pointermove', (e) => {
      if (!press) return;
      const dx = e.clientX - press.x;
      const dy = e.clientY - press.y;
      if (!press.moved && Math.hypot(dx, dy) < 4) return;
      if (!press.moved) { press.moved = true; map.classList.add('dragging'); setFollow(false); }
      view.cx = press.cx - dx / view.scale;
      view.cy = press.cy + dy / view.scale;
      mapDirty = true;
    });
    map.addEventListener('pointerup', (e) => {
      if (press && !press.moved) {
        const rect = map.getBoundingClientRect();
        const id = hit(e.clientX - rect.left, e.clientY - rect.top);
        select(id);
        const row = rows.get(id);
        if (row) row.tr.scrollIntoView({ block: 'nearest' });
      }
      press = null;
      map.classList.remove('dragging');
    });
    map.addEventListener('pointercancel', () => { press = null; map.classList.remove('dragging'); });
    map.addEventListener('wheel', (e) => {
      e.preventDefault();
      const rect = map.getBoundingClientRect();
      const mx = e.clientX - rect.left;
      const my = e.clientY - rect.top;
      const [x, y] = [wx(mx), wy(my)];
      view.scale = Math.min(500, Math.max(0.005, view.scale * Math.exp(-e.deltaY * 0.0015)));
      view.cx = x - (mx - W / 2) / view.scale;
      view.cy = y + (my - H / 2) / view.scale;
      mapDirty = true;
    }, { passive: false });
    $('fit').addEventListener('click', () => { setFollow(false); fit(); });
    $('follow').addEventListener('change', (e) => setFollow(e.target.checked));
    new ResizeObserver(() => { mapDirty = true; chartsDirty = true; }).observe(document.body);
  }

  function setFollow(on) {
    state.follow = on;
    $('follow').checked = on;
    if (on) centreOnSwarm();
  }

  /** The vehicle under a click (screen pixels), or null. */
  function hit(px, py) {
    if (!frame) return null;
    let best = null;
    let bestD = 16;
    for (const v of frame.vehicles) {
      if (!finite(v.x_m) || !finite(v.y_m)) continue;
      const d = Math.hypot(sx(v.x_m) - px, sy(v.y_m) - py);
      if (d < bestD) { bestD = d; best = v.vehicle_id; }
    }
    return best;
  }

  // -- time charts -------------------------------------------------------------------------------

  const CHARTS = [
    { id: 'chart-alpha', title: 'α', unit: '°', key: 'alpha', factor: 180 / Math.PI, colour: '#ffca28', digits: 1 },
    { id: 'chart-error', title: 'formation error', unit: ' m', key: 'err', factor: 1, colour: '#4fc3f7', digits: 2 },
    { id: 'chart-distance', title: 'leader to target', unit: ' m', key: 'dist', factor: 1, colour: '#66bb6a', digits: 1 },
  ];

  function drawChart(spec) {
    const canvas = $(spec.id);
    const c = canvas.getContext('2d');
    const [w, h] = sizeCanvas(canvas, c);
    c.fillStyle = '#0e1319';
    c.fillRect(0, 0, w, h);
    const pad = { l: 54, r: 12, t: 22, b: 16 };
    const ts = chart.t;
    const ys = chart[spec.key];
    let latest = null;
    let lo = 0;
    let hi = 0;
    for (let i = 0; i < ys.length; i += 1) {
      if (!finite(ys[i])) continue;
      const y = ys[i] * spec.factor;
      lo = Math.min(lo, y);
      hi = Math.max(hi, y);
      latest = y;
    }
    c.font = '12px system-ui, sans-serif';
    c.fillStyle = '#93a1b0';
    c.fillText(`${spec.title}  `, pad.l, 15);
    const titleW = c.measureText(`${spec.title}  `).width;
    c.fillStyle = spec.colour;
    c.fillText(latest === null ? DASH : latest.toFixed(spec.digits) + spec.unit, pad.l + titleW, 15);
    if (ts.length < 2 || w < pad.l + pad.r + 10 || h < pad.t + pad.b + 10) return;
    if (hi - lo < 1e-9) { hi += 1; lo -= hi === 1 ? 0 : 1; }
    const span = hi - lo;
    hi += span * 0.05;
    lo -= lo < 0 ? span * 0.05 : 0;
    const t0 = ts[0];
    const t1 = Math.max(ts[ts.length - 1], t0 + 1);
    const X = (t) => pad.l + ((t - t0) / (t1 - t0)) * (w - pad.l - pad.r);
    const Y = (y) => h - pad.b - ((y - lo) / (hi - lo)) * (h - pad.t - pad.b);
    // axes, ticks
    c.strokeStyle = '#1f2933';
    c.lineWidth = 1;
    c.fillStyle = '#5c6b7a';
    c.font = '11px system-ui, sans-serif';
    const ystep = niceStep((hi - lo) / 3);
    for (let y = Math.ceil(lo / ystep) * ystep; y <= hi; y += ystep) {
      const py = Math.round(Y(y)) + 0.5;
      c.beginPath(); c.moveTo(pad.l, py); c.lineTo(w - pad.r, py); c.stroke();
      c.fillText(String(Math.round(y * 1000) / 1000), 4, py + 4);
    }
    const tstep = niceStep((t1 - t0) / 6);
    for (let t = Math.ceil(t0 / tstep) * tstep; t <= t1; t += tstep) {
      const px = Math.round(X(t)) + 0.5;
      c.beginPath(); c.moveTo(px, pad.t); c.lineTo(px, h - pad.b); c.stroke();
      c.fillText(fmtTime(t), px + 2, h - 3);
    }
    if (lo < 0 && hi > 0) {
      c.strokeStyle = '#3a4754';
      c.beginPath(); c.moveTo(pad.l, Y(0)); c.lineTo(w - pad.r, Y(0)); c.stroke();
    }
    // the series: min and max per pixel column, so a long flight costs the canvas's width
    // (null values, e.g. no formation error while a node is unowned, are gaps; a
    // stretch of a single column between gaps is drawn as a dot)
    c.strokeStyle = spec.colour;
    c.fillStyle = spec.colour;
    c.lineWidth = 1.5;
    c.beginPath();
    const dots = [];
    let column = null;
    let cmin = 0;
    let cmax = 0;
    let run = 0;  // columns in the current stretch
    const flush = () => {
      if (column === null) return;
      if (run > 0) c.lineTo(column, Y(cmin)); else c.moveTo(column, Y(cmin));
      c.lineTo(column, Y(cmax));
      run += 1;
    };
    const gap = () => {
      flush();
      if (run === 1) dots.push([column, Y(cmin), Y(cmax)]);
      column = null;
      run = 0;
    };
    for (let i = 0; i < ts.length; i += 1) {
      if (!finite(ys[i]) || !finite(ts[i])) { gap(); continue; }
      const px = Math.round(X(ts[i]));
      const y = ys[i] * spec.factor;
      if (px !== column) { flush(); column = px; cmin = y; cmax = y; } else { cmin = Math.min(cmin, y); cmax = Math.max(cmax, y); }
    }
    gap();
    c.stroke();
    for (const [x, ya, yb] of dots) c.fillRect(x - 1.5, Math.min(ya, yb) - 1.5, 3, Math.abs(yb - ya) + 3);
  }

  // -- the animation loop -----------------------------------------------------------------------

  function animate(now) {
    if (mapDirty) { mapDirty = false; drawMap(); }
    if (tableDirty && frame && now - lastTable >= TABLE_PERIOD_MS) {
      tableDirty = false;
      lastTable = now;
      renderTable();
    }
    if (chartsDirty && now - lastCharts >= CHART_PERIOD_MS) {
      chartsDirty = false;
      lastCharts = now;
      for (const spec of CHARTS) drawChart(spec);
    }
    requestAnimationFrame(animate);
  }

  setupMap();
  setupActions();
  setupReplay();
  setInterval(() => connectionText(), 500);
  connect();
  requestAnimationFrame(animate);
})();
