// MOMA dashboard: polls /state, draws the front with plotly.js, posts omega to /preference.
"use strict";
const fmt = (v, n = 3) => (v === null || v === undefined) ? "-" : "[" + v.map(x => Number(x).toFixed(n)).join(", ") + "]";
let objectives = null, omega = null, plotted = false;

function cell(row, text, cls) {
  const td = row.insertCell();
  td.textContent = text;
  if (cls) td.className = cls;
}

function rejected(values) {
  if (!values) return "-";
  return ["rejected_actions", "rejected_observations", "stale_actions", "preference_disagreements"]
    .filter(k => k in values).map(k => `${k.replace("_", " ")} ${values[k]}`).join(", ") || "0";
}

async function send(w) {
  const res = await fetch("/preference", {method: "POST", headers: {"Content-Type": "application/json"},
                                          body: JSON.stringify({omega: w})});
  const body = await res.json();
  // the sim's verdict (omega's owner), not merely "published"
  document.getElementById("message").textContent = res.ok
    ? `the sim accepted ${fmt(body.active, 2)}` : `not applied: ${body.error}`;
}

function setupControls(d) {
  objectives = d.objectives;
  const slider = document.getElementById("omega-slider");
  if (objectives.length === 2) {
    // the slider is omega_0: its left end is omega (0, 1), all on the second objective; its right end (1, 0)
    document.getElementById("slider-label").textContent = `omega = (${objectives[0]} weight, ${objectives[1]} weight)`;
    document.getElementById("slider-left").textContent = `(0, 1): only ${objectives[1]}`;
    document.getElementById("slider-right").textContent = `(1, 0): only ${objectives[0]}`;
    const show = () => { omega = [Number(slider.value), 1 - Number(slider.value)]; document.getElementById("omega-value").textContent = fmt(omega, 2); };
    slider.addEventListener("input", show);
    slider.addEventListener("change", () => { show(); send(omega); });
    if (d.active_preference) slider.value = d.active_preference[0];
    show();
  } else {  // a simplex picker: barycentric coordinates of the click in the triangle
    document.getElementById("slider-box").style.display = "none";
    const svg = document.getElementById("simplex");
    svg.style.display = "block";
    const P = [[130, 10], [10, 218], [250, 218]];
    svg.innerHTML = `<polygon points="${P.map(p => p.join(",")).join(" ")}" fill="#eef3fb" stroke="#4a78c2"/>` +
      P.map((p, k) => `<text x="${p[0] + (k === 0 ? 6 : k === 1 ? 0 : -60)}" y="${p[1] + (k === 0 ? 10 : -4)}" font-size="11">${objectives[k]}</text>`).join("") +
      `<circle id="pick" r="5" fill="#cf222e" cx="130" cy="149"/>`;
    svg.addEventListener("click", ev => {
      const r = svg.getBoundingClientRect(), x = (ev.clientX - r.left) * 260 / r.width, y = (ev.clientY - r.top) * 230 / r.height;
      const [a, b, c] = P, det = (b[1] - c[1]) * (a[0] - c[0]) + (c[0] - b[0]) * (a[1] - c[1]);
      let l0 = ((b[1] - c[1]) * (x - c[0]) + (c[0] - b[0]) * (y - c[1])) / det;
      let l1 = ((c[1] - a[1]) * (x - c[0]) + (a[0] - c[0]) * (y - c[1])) / det;
      let l = [l0, l1, 1 - l0 - l1].map(v => Math.max(0, v)), s = l.reduce((u, v) => u + v, 0);
      omega = l.map(v => v / s);
      const pick = document.getElementById("pick");
      pick.setAttribute("cx", omega[0] * a[0] + omega[1] * b[0] + omega[2] * c[0]);
      pick.setAttribute("cy", omega[0] * a[1] + omega[1] * b[1] + omega[2] * c[1]);
      document.getElementById("omega-value").textContent = fmt(omega, 2);
      send(omega);
    });
  }
}

// an episode whose omega changed while it ran: "a -> b at step k" (its return mixes both), else its one omega
const segments = e => e.preference_segments || [];
const switched = e => segments(e).length > 1;
const omegaText = e => switched(e)
  ? segments(e).map(([k, w], j) => (j ? ` -> ${fmt(w, 2)} at step ${k}` : fmt(w, 2))).join("") + " (switched)"
  : fmt(e.preference, 2);

function draw(d) {
  const xs = a => a.map(p => p[0]), ys = a => a.map(p => p[1]);
  const front = [...d.front].sort((p, q) => p[0] - q[0]);
  // the offline returns are over offline_episode_steps: live episodes (and this one so far) scaled to that length
  const L = d.offline_episode_steps, scaled = (r, n) => r.map(x => x * L / Math.max(n, 1));
  const kept = d.episodes.filter(e => !switched(e)), mixed = d.episodes.filter(switched);
  const live = kept.map(e => scaled(e["return"], e.steps)), liveMixed = mixed.map(e => scaled(e["return"], e.steps));
  const now = scaled(d.running["return"], d.running.steps);
  const traces = [
    {x: xs(d.returns), y: ys(d.returns), mode: "markers", name: "offline: mean return per omega", marker: {color: "#bbb", size: 6}},
    {x: xs(front), y: ys(front), mode: "lines+markers", name: `offline Pareto front (${front.length})`, marker: {color: "#1f77b4", size: 7}},
    {x: xs(live), y: ys(live), mode: "markers", name: `last live episodes (per ${L} steps)`, marker: {color: "#d62728", symbol: "star", size: 12},
     text: kept.map(e => `episode ${e.episode}, omega ${omegaText(e)}`)},
    {x: xs(liveMixed), y: ys(liveMixed), mode: "markers", name: "episodes whose omega switched mid-episode",
     marker: {color: "#8250df", symbol: "star-open", size: 12}, text: mixed.map(e => `episode ${e.episode}, omega ${omegaText(e)}`)},
    {x: [now[0]], y: [now[1]], mode: "markers", name: `this episode at its rate so far (${d.running.steps} steps)`,
     marker: {color: "#ff7f0e", size: 11, symbol: "diamond"}},
  ];
  const layout = {margin: {l: 60, r: 10, t: 30, b: 50}, xaxis: {title: {text: d.objectives[0]}}, yaxis: {title: {text: d.objectives[1]}},
                  title: {text: `${d.task}: offline front and live episodes`, font: {size: 14}}, legend: {orientation: "h", y: -0.2}};
  Plotly.react("front", traces, layout, {displayModeBar: false});
  plotted = true;
}

function tables(d) {
  document.getElementById("active").textContent = fmt(d.active_preference);
  const eb = document.querySelector("#episodes tbody");
  eb.innerHTML = "";
  for (const e of [...d.episodes].reverse().slice(0, 8)) {
    const r = eb.insertRow();
    cell(r, e.episode); cell(r, omegaText(e), switched(e) ? "switched" : ""); cell(r, fmt(e["return"], 1)); cell(r, e.steps);
  }
  const ab = document.querySelector("#agents tbody");
  ab.innerHTML = "";
  for (const a of d.agents) {
    const r = ab.insertRow(), v = a.sim ? a.sim.values : null;
    r.id = `agent-${a.agent}`;
    cell(r, a.agent);
    cell(r, fmt(a.omega), "omega");
    const st = a.policy || a.sim;
    cell(r, st ? st.message : "no diagnostics yet", st ? `lvl${Math.max(a.sim ? a.sim.level : 0, a.policy ? a.policy.level : 0)}` : "lvl3");
    cell(r, v && "deadline_misses" in v ? v.deadline_misses : "0");
    cell(r, rejected(v));
    cell(r, v && v.round_trip_p50_ms ? `${v.round_trip_p50_ms} / ${v.round_trip_p99_ms}` : "-");
  }
  const s = d.sim;
  document.getElementById("sim").textContent = s ? `${s.message}; steps ${s.values.steps}, episodes ${s.values.episodes}, ` +
    `${s.values.step_rate} steps/s, mode ${s.values.mode}${s.values.paused === "True" ? " (paused)" : ""}, ` +
    `rejected omegas ${s.values.rejected_preferences || 0}` : "no sim diagnostics yet";
}

async function poll() {
  try {
    const d = await (await fetch("/state")).json();
    if (objectives === null) {
      document.getElementById("title").textContent = `MOMA dashboard: ${d.task} (${d.namespace})`;
      setupControls(d);
    }
    draw(d);
    tables(d);
  } catch (e) {
    document.getElementById("message").textContent = `no answer from the dashboard node: ${e}`;
  }
  setTimeout(poll, 300);
}
poll();
