// The live view: each robot's latest frame, pushed over the WebSocket /view/ws, drawn as
// ?overlay=png draws it (service/core/overlay.py: the style arrives in the "hello" message,
// each domain's kind and label with its frame); click a person to enrol them by reference.
"use strict";

(() => {
  const STALE_S = 5; // a robot is marked stale when its last result is older than this
  const RETRY_MIN_MS = 250;
  const RETRY_MAX_MS = 4000;
  const NAME = /^[a-z0-9_-]{1,64}$/;
  const ORDER = { other: 0, human: 1, target: 2 };

  const $ = (id) => document.getElementById(id);
  const base = new URL("../", location.href); // the service's root, whatever prefix it is behind
  const api = (path) => new URL(path, base).href;

  let style = null; // overlay_style() of the service
  let socket = null;
  let retryMs = RETRY_MIN_MS;
  let connected = false;
  let targets = []; // GET /v1/targets
  let targetNames = null; // the names of the last status, as a string
  const robots = new Map(); // name -> robot view (see robotView)
  const lastMatch = new Map(); // target name -> {robot, time}
  let nextRobotId = 0;
  let serverOffset = 0; // server time - local time, seconds

  // -- messages to the operator -------------------------------------------------------------

  function say(text) {
    $("alert").textContent = "";
    $("message").textContent = text;
  }

  function warn(text) {
    $("message").textContent = "";
    $("alert").textContent = text;
  }

  function setConnection(state, text) {
    const el = $("connection");
    el.dataset.state = state;
    if (el.textContent !== text) el.textContent = text; // a status region: announce changes only
  }

  // -- HTTP -----------------------------------------------------------------------------------

  function authHeaders() {
    const token = $("token").value.trim();
    return token ? { Authorization: `Bearer ${token}` } : {};
  }

  async function call(method, path, body) {
    const headers = { ...authHeaders() };
    if (body !== undefined) headers["Content-Type"] = "application/json";
    const response = await fetch(api(path), {
      method,
      headers,
      body: body === undefined ? undefined : JSON.stringify(body),
    });
    let data = null;
    if (response.status !== 204) {
      try {
        data = await response.json();
      } catch {
        data = null;
      }
    }
    if (!response.ok) {
      const message = data && data.error ? data.error.message : `HTTP ${response.status}`;
      const code = data && data.error ? data.error.code : String(response.status);
      const error = new Error(message);
      error.code = code;
      error.status = response.status;
      throw error;
    }
    return data;
  }

  function explain(error) {
    if (error.status === 401 || error.status === 403) {
      return `${error.message} (enter the service's API token under Settings)`;
    }
    return error.message;
  }

  // -- the push channel -----------------------------------------------------------------------

  function connect() {
    const url = new URL("ws", location.href);
    url.protocol = location.protocol === "https:" ? "wss:" : "ws:";
    setConnection("connecting", connected ? "Reconnecting…" : "Connecting…");
    socket = new WebSocket(url);
    socket.onopen = () => {
      retryMs = RETRY_MIN_MS;
      connected = true;
      setConnection("live", "Live");
    };
    socket.onmessage = (event) => {
      let message;
      try {
        message = JSON.parse(event.data);
      } catch {
        return;
      }
      if (message.type === "hello") onHello(message);
      else if (message.type === "frame") onFrame(message);
      else if (message.type === "status") onStatus(message);
    };
    socket.onclose = (event) => {
      const why = event.code === 1013 ? `: ${event.reason || "the service is busy"}` : "";
      setConnection("down", `Disconnected${why}; retrying…`);
      for (const view of robots.values()) view.card.classList.add("stale");
      setTimeout(connect, retryMs);
      retryMs = Math.min(retryMs * 2, RETRY_MAX_MS);
    };
  }

  function onHello(message) {
    style = message.style;
    document.title = `${message.service} live view`;
    renderLegend();
    refreshTargets();
    for (const view of robots.values()) if (view.frame) draw(view);
  }

  function onStatus(message) {
    serverOffset = message.time - Date.now() / 1000;
    for (const row of message.robots) updateStats(robotView(row.robot), row, message.time);
    $("no-robots").hidden = robots.size > 0;
    const names = message.targets.join("\n");
    if (names !== targetNames) {
      targetNames = names;
      refreshTargets();
    } else {
      renderTargetsSeen();
    }
    setConnection("live", message.ready ? "Live" : "Live (service not ready)");
  }

  // -- robots -----------------------------------------------------------------------------------

  function robotView(name) {
    const known = robots.get(name);
    if (known) return known;
    const id = `robot-${nextRobotId++}`;
    const card = document.createElement("article");
    card.className = "robot";
    card.dataset.robot = name;
    card.setAttribute("aria-labelledby", `${id}-title`);
    card.innerHTML = `
      <header>
        <h3 id="${id}-title"></h3>
        <span class="matches" data-role="matches"></span>
        <span class="stale-note" data-role="stale"></span>
        <button type="button" data-role="pause" aria-pressed="false">Pause</button>
      </header>
      <dl class="stats">
        <div><dt>Rate</dt><dd data-stat="rate">–</dd></div>
        <div><dt>Latency</dt><dd data-stat="latency">–</dd></div>
        <div><dt>Dropped</dt><dd data-stat="dropped">0</dd></div>
        <div><dt>Errors</dt><dd data-stat="errors">0</dd></div>
        <div><dt>Last seen</dt><dd data-stat="seen">never</dd></div>
      </dl>
      <figure>
        <canvas width="640" height="480" role="img"></canvas>
        <figcaption data-role="caption">No frame yet.</figcaption>
      </figure>
      <ul class="domains" aria-label=""></ul>`;
    card.querySelector("h3").textContent = name;
    const view = {
      name,
      card,
      canvas: card.querySelector("canvas"),
      caption: card.querySelector('[data-role="caption"]'),
      list: card.querySelector(".domains"),
      pause: card.querySelector('[data-role="pause"]'),
      frame: null, // the message drawn
      image: null,
      incoming: null, // the newest message not drawn yet
      decoding: false,
      paused: false,
    };
    view.canvas.setAttribute("aria-label", `Latest frame of ${name}: none yet`);
    view.pause.setAttribute("aria-label", `Pause ${name}`);
    view.list.setAttribute("aria-label", `Domains in the latest frame of ${name}`);
    view.canvas.addEventListener("click", (event) => onCanvasClick(view, event));
    view.pause.addEventListener("click", () => {
      view.paused = !view.paused;
      view.pause.setAttribute("aria-pressed", String(view.paused)); // pressed: paused
      if (!view.paused && view.incoming) decodeLoop(view);
    });
    robots.set(name, view);
    insertSorted($("robots"), card, name);
    $("no-robots").hidden = true;
    return view;
  }

  function insertSorted(container, card, name) {
    const after = [...container.children].find((c) => c.dataset.robot > name);
    container.insertBefore(card, after || null);
  }

  function onFrame(message) {
    const view = robotView(message.robot);
    view.incoming = message; // latest wins: an older message not yet drawn is dropped
    if (!view.decoding && !view.paused) decodeLoop(view);
  }

  async function decodeLoop(view) {
    view.decoding = true;
    try {
      while (view.incoming && !view.paused) {
        const message = view.incoming;
        view.incoming = null;
        const image = new Image();
        image.src = message.image;
        try {
          await image.decode();
        } catch {
          continue;
        }
        view.frame = message;
        view.image = image;
        noteMatches(message);
        if (style) draw(view);
        renderDomains(view);
        renderTargetsSeen();
      }
    } finally {
      view.decoding = false;
    }
  }

  function noteMatches(message) {
    const now = message.published;
    for (const domain of message.domains) {
      for (const [name, match] of Object.entries(domain.targets || {})) {
        if (match.is_target) lastMatch.set(name, { robot: message.robot, time: now });
      }
    }
  }

  function updateStats(view, row, now) {
    const set = (key, text) => {
      view.card.querySelector(`[data-stat="${key}"]`).textContent = text;
    };
    set("rate", `${row.rate_hz.toFixed(1)} /s`);
    set("latency", row.latency_ms == null ? "–" : `${row.latency_ms.toFixed(0)} ms`);
    set("dropped", String(row.dropped));
    set("errors", String(row.errors));
    const age = row.last_seen == null ? null : Math.max(0, now - row.last_seen);
    set("seen", age == null ? "never" : `${ago(age)} ago`);
    const stale = age == null || age > STALE_S;
    view.card.classList.toggle("stale", stale);
    view.card.querySelector('[data-role="stale"]').textContent =
      age != null && age > STALE_S ? `no result for ${ago(age)}` : "";
  }

  function ago(seconds) {
    if (seconds < 10) return `${seconds.toFixed(1)} s`;
    if (seconds < 120) return `${Math.round(seconds)} s`;
    if (seconds < 7200) return `${Math.round(seconds / 60)} min`;
    return `${Math.round(seconds / 3600)} h`;
  }

  // -- drawing: the same as service/core/overlay.py ----------------------------------------

  function draw(view) {
    const { frame, image, canvas } = view;
    if (!frame || !image || !style) return;
    if (canvas.width !== frame.width) canvas.width = frame.width;
    if (canvas.height !== frame.height) canvas.height = frame.height;
    const ctx = canvas.getContext("2d");
    ctx.drawImage(image, 0, 0, frame.width, frame.height);
    const scale = Math.max(1, frame.height / style.reference_rows);
    const domains = [...frame.domains].sort((a, b) => ORDER[a.kind] - ORDER[b.kind]);
    ctx.lineJoin = "round";
    ctx.lineCap = "round";
    for (const domain of domains) {
      const width = Math.max(1, Math.round(style.widths[domain.kind] * scale));
      ctx.beginPath();
      domain.contour.forEach(([x, y], i) => (i ? ctx.lineTo(x, y) : ctx.moveTo(x, y)));
      ctx.closePath();
      ctx.strokeStyle = style.halo;
      ctx.lineWidth = width + style.halo_extra;
      ctx.stroke();
      ctx.strokeStyle = style.colours[domain.kind];
      ctx.lineWidth = width;
      ctx.stroke();
    }
    for (const domain of domains) {
      drawLabel(ctx, domain.label, domain.bbox[0], domain.bbox[1] - 2, style.colours[domain.kind], frame);
    }
    const humans = frame.domains.filter((d) => d.is_human).length;
    const matches = frame.domains.filter((d) => d.kind === "target").length;
    const count = (n, one, many) => `${n} ${n === 1 ? one : many}`;
    canvas.setAttribute(
      "aria-label",
      `Latest frame of ${view.name}: ${count(frame.domains.length, "domain", "domains")}, ` +
        `${count(humans, "person", "people")}, ` +
        (matches ? `${count(matches, "target match", "target matches")}` : "no target match"),
    );
    canvas.dataset.frameId = frame.frame_id;
    canvas.dataset.seq = String(frame.seq);
    view.card.dataset.frameId = frame.frame_id;
  }

  function drawLabel(ctx, lines, x, y, colour, frame) {
    const px = Math.max(style.label_min_px, Math.round(frame.height * style.label_fraction));
    const pad = Math.max(2, Math.floor(px / 3));
    const lineHeight = px + 2 * pad;
    ctx.font = `600 ${Math.round(px / 0.72)}px sans-serif`; // cap height ~0.72 em
    const width = Math.max(...lines.map((line) => ctx.measureText(line).width));
    const boxW = Math.ceil(width) + 2 * pad;
    const boxH = lineHeight * lines.length;
    const left = Math.min(Math.max(x, 0), Math.max(frame.width - boxW, 0));
    const top = Math.min(Math.max(y - boxH, 0), Math.max(frame.height - boxH, 0));
    ctx.fillStyle = colour;
    ctx.fillRect(left, top, boxW, boxH);
    ctx.strokeStyle = style.halo;
    ctx.lineWidth = 1;
    ctx.strokeRect(left + 0.5, top + 0.5, boxW - 1, boxH - 1);
    ctx.fillStyle = style.text;
    ctx.textBaseline = "alphabetic";
    lines.forEach((line, i) => ctx.fillText(line, left + pad, top + i * lineHeight + pad + px));
  }

  function renderLegend() {
    const legend = $("legend");
    legend.textContent = "";
    const names = { target: "matches a target", human: "person", other: "not a person" };
    for (const kind of ["target", "human", "other"]) {
      const item = document.createElement("li");
      const swatch = document.createElement("span");
      swatch.className = "swatch";
      swatch.setAttribute("aria-hidden", "true");
      swatch.style.color = style.colours[kind];
      swatch.style.borderTopWidth = `${style.widths[kind] + 2}px`;
      item.append(swatch, names[kind]);
      legend.append(item);
    }
  }

  // -- the domains of a frame, as buttons (the keyboard's way to enrol) -----------------------

  function domainText(domain) {
    const parts = [`#${domain.id}`, domain.is_human ? "person" : "not a person", `human ${domain.human.toFixed(2)}`];
    const scored = Object.entries(domain.targets || {});
    for (const [name, match] of scored.sort((a, b) => b[1].membership - a[1].membership)) {
      parts.push(`${name} ${match.membership.toFixed(2)}${match.is_target ? " match" : ""}`);
    }
    return parts.join(", ");
  }

  function renderDomains(view) {
    const frame = view.frame;
    const list = view.list;
    const want = frame.domains;
    // Reuse items by position so that a focused button keeps its focus from frame to frame.
    while (list.children.length > want.length) list.lastElementChild.remove();
    want.forEach((domain, i) => {
      let item = list.children[i];
      const kind = domain.is_human ? "button" : "text";
      if (!item || item.dataset.type !== kind) {
        const fresh = document.createElement("li");
        fresh.dataset.type = kind;
        if (kind === "button") {
          const button = document.createElement("button");
          button.type = "button";
          button.addEventListener("click", () => {
            const current = view.frame.domains[Number(button.dataset.index)];
            if (current) startEnrol(view, view.frame, current);
          });
          fresh.append(button);
        }
        if (item) item.replaceWith(fresh);
        else list.append(fresh);
        item = fresh;
      }
      const text = domainText(domain);
      item.className = domain.kind;
      if (kind === "button") {
        const button = item.firstElementChild;
        button.dataset.index = String(i);
        button.dataset.domain = String(domain.id);
        button.dataset.kind = domain.kind;
        button.textContent = text;
        button.setAttribute("aria-label", `${text}. Enrol as a target`);
      } else {
        item.textContent = text;
      }
    });
    const matched = new Set();
    for (const domain of want) if (domain.kind === "target" && domain.target_name) matched.add(domain.target_name);
    for (const domain of want) {
      for (const [name, match] of Object.entries(domain.targets || {})) if (match.is_target) matched.add(name);
    }
    view.card.querySelector('[data-role="matches"]').textContent = matched.size
      ? `Found: ${[...matched].sort().join(", ")}`
      : "";
    const source = frame.has_colour ? "colour" : "depth (no colour)";
    const id = frame.frame_id ? `frame ${frame.frame_id}` : "frame without an id (cannot be enrolled)";
    view.caption.textContent = `${id} · ${source} · ${frame.width}×${frame.height}`;
  }

  // -- point and enrol ---------------------------------------------------------------------

  function inside(contour, x, y) {
    let hit = false;
    for (let i = 0, j = contour.length - 1; i < contour.length; j = i++) {
      const [xi, yi] = contour[i];
      const [xj, yj] = contour[j];
      if (yi > y !== yj > y && x < ((xj - xi) * (y - yi)) / (yj - yi) + xi) hit = !hit;
    }
    return hit;
  }

  function domainAt(frame, x, y) {
    const inBox = (d) => x >= d.bbox[0] && x <= d.bbox[2] && y >= d.bbox[1] && y <= d.bbox[3];
    const area = (d) => (d.bbox[2] - d.bbox[0] + 1) * (d.bbox[3] - d.bbox[1] + 1);
    const hits = frame.domains.filter((d) => inside(d.contour, x, y) || inBox(d));
    hits.sort((a, b) => Number(b.is_human) - Number(a.is_human) || area(a) - area(b));
    return hits[0] || null;
  }

  function onCanvasClick(view, event) {
    const frame = view.frame;
    if (!frame) return;
    const rect = view.canvas.getBoundingClientRect();
    const x = ((event.clientX - rect.left) * frame.width) / rect.width;
    const y = ((event.clientY - rect.top) * frame.height) / rect.height;
    const domain = domainAt(frame, x, y);
    if (!domain) {
      say(`No domain at that point of ${view.name}'s frame: click inside a contour.`);
      return;
    }
    startEnrol(view, frame, domain);
  }

  let enrolling = null; // {view, reference, returnFocus}

  async function startEnrol(view, frame, domain) {
    if (!domain.is_human) {
      warn(`#${domain.id} is not judged a person (human ${domain.human.toFixed(2)}); only people can be enrolled.`);
      return;
    }
    if (!frame.frame_id) {
      warn(`${view.name}'s frames carry no frame id, so a person in them cannot be enrolled by reference.`);
      return;
    }
    const reference = { robot: view.name, frame_id: frame.frame_id, domain_id: domain.id };
    try {
      await call("POST", "view/hold", { robot: reference.robot, frame_id: reference.frame_id });
    } catch (error) {
      warn(`Cannot enrol from that frame: ${explain(error)}`);
      return;
    }
    enrolling = { view, reference, returnFocus: document.activeElement };
    drawCrop(view.image, frame, domain);
    $("enrol-title").textContent = `Search for person #${domain.id} of ${view.name}`;
    $("enrol-name").value = "";
    $("enrol-note").textContent = "";
    $("enrol-submit").disabled = false;
    $("enrol").showModal();
    $("enrol-name").focus();
  }

  function drawCrop(image, frame, domain) {
    const crop = $("enrol-crop");
    const sx = image.naturalWidth / frame.width;
    const sy = image.naturalHeight / frame.height;
    const [x0, y0, x1, y1] = domain.bbox;
    const w = Math.max(1, Math.round((x1 - x0 + 1) * sx));
    const h = Math.max(1, Math.round((y1 - y0 + 1) * sy));
    crop.width = w;
    crop.height = h;
    crop.getContext("2d").drawImage(image, x0 * sx, y0 * sy, w, h, 0, 0, w, h);
  }

  async function submitEnrol(event) {
    event.preventDefault();
    if (!enrolling) return;
    const name = $("enrol-name").value.trim();
    if (!NAME.test(name)) {
      $("enrol-note").textContent = "Use 1–64 characters of a–z, 0–9, “_” and “-”.";
      $("enrol-name").focus();
      return;
    }
    const { reference } = enrolling;
    $("enrol-submit").disabled = true;
    $("enrol-note").textContent = "Enrolling…";
    try {
      // the frame is put back among the recent frames, however many came since the click
      await call("POST", "view/hold", { robot: reference.robot, frame_id: reference.frame_id });
      const result = await call("POST", `v1/targets/${encodeURIComponent(name)}`, { examples: [reference] });
      closeEnrol();
      const warnings = result.warnings && result.warnings.length ? ` Warnings: ${result.warnings.join("; ")}` : "";
      say(`${result.replaced ? "Re-enrolled" : "Enrolled"} ${name} from person #${reference.domain_id} of ${reference.robot}.${warnings}`);
      await refreshTargets();
    } catch (error) {
      $("enrol-submit").disabled = false;
      $("enrol-note").textContent = `Not enrolled: ${explain(error)}`;
    }
  }

  function closeEnrol() {
    const dialog = $("enrol");
    if (dialog.open) dialog.close();
  }

  function onEnrolClosed() {
    const focus = enrolling && enrolling.returnFocus;
    enrolling = null;
    if (focus && document.contains(focus)) focus.focus();
  }

  function onNameInput() {
    const name = $("enrol-name").value.trim();
    const existing = targets.find((t) => t.name === name);
    $("enrol-note").textContent = existing
      ? existing.fixed
        ? `${name} comes from a fixed model file and cannot be replaced.`
        : `${name} exists: enrolling replaces it.`
      : "";
  }

  // -- targets -------------------------------------------------------------------------------

  async function refreshTargets() {
    if (!connected) return;
    try {
      const data = await call("GET", "v1/targets");
      targets = data.targets;
    } catch (error) {
      warn(`Could not list the targets: ${explain(error)}`);
      return;
    }
    renderTargets();
  }

  function renderTargets() {
    const list = $("targets");
    const shown = Array.from(list.children, (item) => item.dataset.target).join("\n");
    if (shown === targets.map((t) => t.name).join("\n") && shown !== "") {
      // the same targets: keep their rows (a focused or armed Delete button stays as it is)
      renderTargetsSeen();
      return;
    }
    list.textContent = "";
    $("no-targets").hidden = targets.length > 0;
    for (const target of targets) {
      const item = document.createElement("li");
      item.dataset.target = target.name;
      const name = document.createElement("span");
      name.className = "name";
      name.textContent = target.name;
      const meta = document.createElement("span");
      meta.className = "meta";
      meta.dataset.role = "meta";
      const remove = document.createElement("button");
      remove.type = "button";
      remove.className = "danger";
      remove.textContent = "Delete";
      remove.setAttribute("aria-label", `Delete target ${target.name}`);
      if (target.fixed) {
        remove.disabled = true;
        remove.title = "loaded from a fixed model file: read-only";
      }
      remove.addEventListener("click", () => deleteTarget(target.name, remove));
      item.append(name, meta, remove);
      list.append(item);
    }
    renderTargetsSeen();
  }

  function renderTargetsSeen() {
    const now = Date.now() / 1000 + serverOffset;
    for (const item of $("targets").children) {
      const target = targets.find((t) => t.name === item.dataset.target);
      if (!target) continue;
      const seen = lastMatch.get(target.name);
      const examples = target.n_positives == null ? "" : `${target.n_positives} example${target.n_positives === 1 ? "" : "s"}, `;
      const where = seen ? `found on ${seen.robot} ${ago(Math.max(0, now - seen.time))} ago` : "not found yet";
      item.querySelector('[data-role="meta"]').textContent =
        `${examples}threshold ${target.threshold.toFixed(2)}${target.fixed ? ", fixed" : ""}; ${where}`;
    }
  }

  async function deleteTarget(name, button) {
    if (button.dataset.confirm !== "yes") {
      // two steps, without a modal confirm(): the first press arms the button for 5 s
      button.dataset.confirm = "yes";
      button.textContent = "Confirm delete";
      button.setAttribute("aria-label", `Press again to delete target ${name}`);
      setTimeout(() => {
        if (!document.contains(button)) return;
        button.dataset.confirm = "";
        button.textContent = "Delete";
        button.setAttribute("aria-label", `Delete target ${name}`);
      }, 5000);
      return;
    }
    button.disabled = true;
    try {
      await call("DELETE", `v1/targets/${encodeURIComponent(name)}`);
      lastMatch.delete(name);
      say(`Deleted target ${name}.`);
    } catch (error) {
      warn(`Could not delete ${name}: ${explain(error)}`);
      button.disabled = false;
    }
    await refreshTargets();
  }

  // -- start -----------------------------------------------------------------------------------

  function start() {
    const token = $("token");
    token.value = sessionStorage.getItem("fcm-people-token") || "";
    token.addEventListener("change", () => sessionStorage.setItem("fcm-people-token", token.value.trim()));
    $("enrol-form").addEventListener("submit", submitEnrol);
    $("enrol-cancel").addEventListener("click", closeEnrol);
    $("enrol").addEventListener("close", onEnrolClosed);
    $("enrol-name").addEventListener("input", onNameInput);
    connect();
  }

  start();
})();
