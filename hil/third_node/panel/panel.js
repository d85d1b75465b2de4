// The live panel's page script (hil/third_node/panel/page.py inlines it): samples -> Bokeh's data
// source, the bus table, the DTCs, and the controls -> JSON commands on the websocket.
const CFG = JSON.parse(document.getElementById('cfg').textContent);
let nextSeq = 0, received = 0, ws = null, source = null;
window.panelStats = {received: 0, lastSeq: -1, gaps: 0};  // gaps: samples the page never got
const $ = (id) => document.getElementById(id);
function status(text, bad) { const s = $('status'); s.textContent = text; s.className = bad ? 'bad' : ''; }
function findSource() {
  if (source) return source;
  for (const doc of Bokeh.documents) { const m = doc.get_model_by_name('samples'); if (m) source = m; }
  return source;
}
function onSamples(msg) {
  const src = findSource(); if (!src) return;
  const rows = msg.rows.filter((r) => r.seq >= nextSeq);
  if (!rows.length) return;
  if (rows[0].seq > nextSeq) window.panelStats.gaps += rows[0].seq - nextSeq;
  const data = {};
  for (const c of CFG.columns) data[c] = rows.map((r) => (r[c] === null ? NaN : r[c]));
  src.stream(data, CFG.rollover);
  nextSeq = rows[rows.length - 1].seq + 1; received += rows.length;
  window.panelStats.received = received; window.panelStats.lastSeq = nextSeq - 1;
  const last = rows[rows.length - 1];
  $('samples').textContent = received; $('seq').textContent = last.seq;
  $('now').textContent = `t = ${last.t_s.toFixed(2)} s, ${CFG.modes[last.mode] ?? '-'}, ` +
      `${(last.v_host_kmh ?? NaN).toFixed(1)} km/h` + (last.warning ? ', WARNING' : '') +
      (last.takeover ? ', TAKEOVER' : '');
  $('mode').textContent = CFG.modes[last.mode] ?? '-';
}
function row(values, css) {  // text only: nothing from the bus is ever parsed as HTML
  const tr = document.createElement('tr'); if (css) tr.className = css;
  for (const v of values) { const td = document.createElement('td'); td.textContent = v ?? '-'; tr.appendChild(td); }
  return tr;
}
function onBus(msg) {
  $('bus').replaceChildren(...msg.rows.map((r) => row([r.id, r.name, r.rate_hz, r.dbc_hz, r.age_ms,
      r.crc, r.counter, r.frames], r.off ? 'off' : '')));
}
function onDtc(msg) {
  const item = (text) => { const li = document.createElement('li'); li.textContent = text; return li; };
  if (msg.error) { $('dtc').replaceChildren(item(msg.error)); return; }
  $('dtc').replaceChildren(...(msg.dtcs.length ? msg.dtcs.map((d) => item(`${d.code} ${d.name} (${d.status_bits.join(', ')})`))
                                              : [item('no DTC')]));
}
function connect() {
  ws = new WebSocket(location.href.replace(/^http/, 'ws').replace(/\/?$/, '/ws'));
  ws.onopen = () => { status('connected'); ws.send(JSON.stringify({type: 'from', seq: nextSeq})); };
  ws.onclose = () => { status('disconnected: the bus or the run has ended (reload to retry)', true); };
  ws.onmessage = (ev) => {
    const msg = JSON.parse(ev.data);
    if (msg.type === 'samples') onSamples(msg);
    else if (msg.type === 'bus') onBus(msg);
    else if (msg.type === 'dtc') onDtc(msg);
    else if (msg.type === 'ack') { $('reply').textContent = msg.text; $('reply').className = ''; }
    else if (msg.type === 'error') { $('reply').textContent = msg.text; $('reply').className = 'bad'; }
  };
}
function send(cmd) { if (ws && ws.readyState === 1) ws.send(JSON.stringify(cmd)); }
document.querySelectorAll('button[data-what]').forEach((b) => b.addEventListener('click', () =>
  send({type: 'inject', what: b.dataset.what, value: b.dataset.value ?? $(b.dataset.input).value})));
$('fault-go').addEventListener('click', () => send({type: 'fault', kind: $('fault-kind').value,
  message: $('fault-message').value, duration: parseFloat($('fault-duration').value || '0')}));
window.addEventListener('load', () => { const wait = () => (findSource() ? connect() : setTimeout(wait, 50)); wait(); });
