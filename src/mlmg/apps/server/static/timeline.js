// The viewer's timeline: under the 3D view, a lane per layer with the clip it showed over the last
// WINDOW seconds, blends hatched, commands as flags; a press or drag on the lanes holds the figure at
// that moment (the pose the page was sent then), "live" returns to now.
//
// The lanes are made from the events the server sends, by the rules of mlmg.apps.timeline (the
// same as `mlmg plot timeline`): a layer shows the event's clip from `start`, `take-over` and
// `fade-in`, a transition's `to` from its blend's end (`blend` seconds on), its parent's from
// `release`. The poses to scrub over are the frames this page was sent, kept for WINDOW seconds:
// the websocket delivers every frame the server made for this tab, in order, each stamped with its
// motion time, so the page holds exactly what played (the download holds the same) without asking.

export const WINDOW = 30; // seconds shown and kept
const TAKES_CLIP = new Set(["start", "take-over", "fade-in"]);
const BLENDS = new Set(["transition", "fade-in", "forced-blend", "sync-blend", "fade-out"]);
const LANE = 20; // px per lane
const GAP = 4;
const FLAGS = 16; // px above the lanes for the commands
const AXIS = 16; // px below them for the seconds
const GUTTER = 92; // px left of them for the layer names
const FONT = "11px system-ui, 'DejaVu Sans', sans-serif";
const REDRAW_MS = 100; // 10 redraws a second (the lanes move 2 px a redraw): ~2 ms each in software Chromium, 1 % of its main thread

/** One hue per clip name, the same in every lane and every session. */
function clipColour(name, alpha) {
  let hash = 0;
  for (const ch of name) hash = (hash * 31 + ch.codePointAt(0)) >>> 0;
  return `hsla(${(hash * 137.508) % 360}, 58%, 56%, ${alpha})`;
}

const ELIDED = new Map(); // (text, whole px of room) -> label: a bar's width changes only while it grows
const ELIDED_MAX = 2000;

/** ``text`` if it fits in ``room`` px, else its longest start that fits with "…" (two letters at least), else "". */
function elided(ctx, text, room) {
  if (room <= 0) return "";
  const key = `${Math.floor(room)}|${text}`;
  let label = ELIDED.get(key);
  if (label === undefined) {
    if (ELIDED.size >= ELIDED_MAX) ELIDED.clear();
    label = measured(ctx, text, Math.floor(room));
    ELIDED.set(key, label);
  }
  return label;
}

function measured(ctx, text, room) {
  if (ctx.measureText(text).width <= room) return text;
  let lo = 0;
  let hi = text.length;
  while (lo < hi) {
    const mid = (lo + hi + 1) >> 1;
    if (ctx.measureText(`${text.slice(0, mid)}…`).width <= room) lo = mid;
    else hi = mid - 1;
  }
  return lo >= 2 ? `${text.slice(0, lo)}…` : "";
}

/** Depth-first layer order (root first, each layer followed by its subtree), with each one's depth. */
function depthFirst(layers) {
  const order = [];
  const visit = (i, depth) => {
    order.push({ index: i, depth });
    layers.forEach((l, c) => { if (l.parent === i) visit(c, depth + 1); });
  };
  layers.forEach((l, i) => { if (l.parent < 0) visit(i, 0); });
  return order;
}

export class Timeline {
  /** ``hold(frame)`` shows a kept frame (its Float32Array) in the 3D view; ``pause(on)`` asks the server. */
  constructor(container, info, { hold, pause, isPaused }) {
    this.info = info;
    this.hold = hold;
    this.pause = pause;
    this.isPaused = isPaused;
    this.layers = info.layers.map((l) => ({ name: l.name, parent: l.parent }));
    this.index = new Map(this.layers.map((l, i) => [l.name, i]));
    this.order = depthFirst(this.layers);
    this.own = this.layers.map(() => [[0, null]]); // per layer: [from, own clip or null (follows)]
    this.blends = this.layers.map(() => []); // per layer: [start, end]
    this.pending = this.layers.map(() => null); // a transition's switch at its blend's end: [time, clip]
    this.commands = [];
    this.frames = []; // the frames received, oldest first, for WINDOW seconds
    this.now = 0;
    this.held = null; // the motion time scrubbed to, or null when live
    this.pausedByScrub = false;
    this.stale = true;

    this.canvas = container.querySelector("canvas");
    this.liveButton = container.querySelector("#timeline-live");
    this.readout = container.querySelector("#timeline-at");
    this.height = FLAGS + this.layers.length * (LANE + GAP) + AXIS;
    this.canvas.style.height = `${this.height}px`;
    this.liveButton.addEventListener("click", () => this.live());
    let dragging = false;
    this.canvas.addEventListener("pointerdown", (ev) => {
      if (ev.button !== 0 || ev.offsetX < GUTTER) return;
      dragging = true;
      this.canvas.setPointerCapture(ev.pointerId);
      this.scrub(this.timeAt(ev.offsetX));
    });
    this.canvas.addEventListener("pointermove", (ev) => { if (dragging) this.scrub(this.timeAt(ev.offsetX)); });
    this.canvas.addEventListener("pointerup", () => { dragging = false; });
    new ResizeObserver(() => { this.stale = true; }).observe(this.canvas);
    this.showState();
  }

  // --- what arrives ----------------------------------------------------------------------------

  /** Events as the server sends them, in the order logged. */
  addEvents(events) {
    for (const e of events) {
      const li = this.index.get(e.layer);
      if (li === undefined) continue;
      const switchAt = this.pending[li];
      if (switchAt && switchAt[0] <= e.time) {
        this.own[li].push(switchAt);
        this.pending[li] = null;
      }
      if (e.event === "command") this.commands.push({ time: e.time, text: e.detail ?? "" });
      if (BLENDS.has(e.event) && e.blend > 0) this.blends[li].push([e.time, e.time + e.blend]);
      if (TAKES_CLIP.has(e.event)) this.own[li].push([e.time, e.clip]);
      else if (e.event === "transition") this.pending[li] = [e.time + (e.blend ?? 0), e.to];
      else if (e.event === "release") {
        this.pending[li] = null;
        this.own[li].push([e.time, null]);
      }
    }
    this.stale = true;
  }

  /** A frame as received (header: frame count, motion time, ...); kept for scrubbing. */
  addFrame(data) {
    this.frames.push(data);
    this.now = Math.max(this.now, data[1]);
    const oldest = this.now - WINDOW;
    let drop = 0;
    while (drop < this.frames.length - 1 && this.frames[drop][1] <= oldest) drop += 1;
    if (drop) this.frames.splice(0, drop);
    this.received = (this.received ?? 0) + 1;
    if (this.received % 300 === 0) this.forget(oldest);
    this.stale = true;
  }

  /** Drop what ended before ``t`` (keeping each layer's state at ``t``): a long session stays small. */
  forget(t) {
    for (const changes of this.own) {
      let keep = 0;
      while (keep + 1 < changes.length && changes[keep + 1][0] <= t) keep += 1;
      if (keep) changes.splice(0, keep);
    }
    this.blends = this.blends.map((spans) => spans.filter(([, end]) => end > t));
    this.commands = this.commands.filter((c) => c.time > t - WINDOW);
  }

  // --- scrubbing -------------------------------------------------------------------------------

  timeAt(x) {
    const width = this.canvas.clientWidth - GUTTER;
    return this.now - WINDOW + ((x - GUTTER) / Math.max(width, 1)) * WINDOW;
  }

  /** The kept frame shown at motion time ``t``: the first whose end (its header time) is after ``t``. */
  frameAt(t) {
    const frames = this.frames;
    let lo = 0;
    let hi = frames.length - 1;
    while (lo < hi) {
      const mid = (lo + hi) >> 1;
      if (frames[mid][1] > t) hi = mid;
      else lo = mid + 1;
    }
    return frames[lo];
  }

  /** Hold the figure at motion time ``t`` (within the frames kept), pausing the motion while held. */
  scrub(t) {
    if (!this.frames.length) return;
    const first = this.frames[0][1] - 1 / this.info.fps;
    this.held = Math.min(Math.max(t, first), this.now - 1e-6);
    if (!this.isPaused() && !this.pausedByScrub) {
      this.pausedByScrub = true;
      this.pause(true);
    }
    this.hold(this.frameAt(this.held));
    this.showState();
  }

  /** Back to now: the newest frame, and playing again if scrubbing paused it (or ``play``). */
  live(play = false) {
    if (this.held === null) return;
    this.held = null;
    if (this.frames.length) this.hold(this.frames[this.frames.length - 1]);
    if (this.pausedByScrub || play) this.pause(false);
    this.pausedByScrub = false;
    this.showState();
  }

  get scrubbing() {
    return this.held !== null;
  }

  showState() {
    this.liveButton.disabled = this.held === null;
    this.liveButton.classList.toggle("on", this.held !== null);
    this.readout.textContent = this.held === null ? "live" : `at ${this.held.toFixed(2)} s (${(this.held - this.now).toFixed(2)} s)`;
    this.stale = true;
  }

  // --- the lanes ---------------------------------------------------------------------------------

  /** Each layer's segments and blends over [from, to], in depth-first order, as the rules make them. */
  lanes(from, to) {
    const resolved = this.layers.map(() => null);
    const shared = this.layers.map(() => null);
    for (const { index: li } of this.order) {
      const parent = this.layers[li].parent;
      const segments = [];
      const blends = this.blends[li].map(([s, e]) => ({ start: s, end: Math.min(e, to), own: true }));
      // a switch still pending counts once it is due (it is kept only at the layer's next event, as the
      // events file's reader does: an event before it, a release, may still cancel it)
      const due = this.pending[li] && this.pending[li][0] < to ? [this.pending[li]] : [];
      const changes = [...this.own[li], ...due];
      changes.forEach(([start, clip], k) => {
        const end = Math.min(k + 1 < changes.length ? changes[k + 1][0] : to, to);
        if (end <= start) return;
        if (clip !== null) segments.push({ start, end, clip, own: true });
        else if (parent >= 0) {
          for (const s of resolved[parent]) {
            if (s.end > start && s.start < end) segments.push({ start: Math.max(s.start, start), end: Math.min(s.end, end), clip: s.clip, own: false });
          }
          for (const b of shared[parent]) {
            if (b.end > start && b.start < end) blends.push({ start: Math.max(b.start, start), end: Math.min(b.end, end), own: false });
          }
        }
      });
      resolved[li] = merged(segments);
      shared[li] = blends.sort((a, b) => a.start - b.start);
    }
    const clip = (items) => items
      .filter((s) => s.end > from && s.start < to && s.end > s.start)
      .map((s) => ({ ...s, start: Math.max(s.start, from), end: Math.min(s.end, to) }));
    return this.order.map(({ index: li, depth }) => ({
      name: this.layers[li].name, depth, segments: clip(resolved[li]), blends: clip(shared[li]),
    }));
  }

  /** What the timeline shows now, for tests and the console (times in seconds, boxes in client px). */
  shown() {
    const from = this.now - WINDOW;
    const box = this.canvas.getBoundingClientRect();
    return {
      now: this.now,
      from,
      held: this.held,
      lanes: this.lanes(Math.max(from, 0), this.now),
      commands: this.commands.filter((c) => c.time >= from),
      area: { left: box.left + GUTTER, width: box.width - GUTTER, top: box.top + FLAGS, height: this.layers.length * (LANE + GAP) },
      kept: this.frames.length ? [this.frames[0][1] - 1 / this.info.fps, this.now] : null,
    };
  }

  /** Redraw when something changed, at most every REDRAW_MS (``at``: the animation frame's time). */
  draw(at) {
    if (!this.stale || at - (this.drawnAt ?? -Infinity) < REDRAW_MS) return;
    this.stale = false;
    this.drawnAt = at;
    const canvas = this.canvas;
    const ratio = window.devicePixelRatio || 1;
    const w = canvas.clientWidth;
    const hgt = this.height;
    if (!w) return;
    if (canvas.width !== Math.round(w * ratio) || canvas.height !== Math.round(hgt * ratio)) {
      canvas.width = Math.round(w * ratio);
      canvas.height = Math.round(hgt * ratio);
    }
    const ctx = canvas.getContext("2d");
    ctx.setTransform(ratio, 0, 0, ratio, 0, 0);
    ctx.clearRect(0, 0, w, hgt);
    ctx.font = FONT;
    ctx.textBaseline = "middle";
    const from = this.now - WINDOW;
    const span = w - GUTTER;
    const x = (t) => GUTTER + ((t - from) / WINDOW) * span;
    const hatch = this.hatch(ctx);
    this.lanes(Math.max(from, 0), this.now).forEach((lane, k) => {
      const top = FLAGS + k * (LANE + GAP);
      ctx.fillStyle = "#93a0b5";
      ctx.textAlign = "left";
      ctx.fillText(elided(ctx, `${"  ".repeat(lane.depth)}${lane.name}`, GUTTER - 8), 4, top + LANE / 2);
      for (const s of lane.segments) {
        const x0 = x(s.start);
        const x1 = x(s.end);
        ctx.fillStyle = clipColour(s.clip, s.own ? 0.95 : 0.35);
        ctx.fillRect(x0, top, Math.max(x1 - x0 - 1, 1), LANE);
        const label = elided(ctx, s.clip, x1 - x0 - 6);
        if (label) {
          ctx.fillStyle = s.own ? "#10141b" : "#c3cede";
          ctx.textAlign = "center";
          ctx.fillText(label, (x0 + x1) / 2, top + LANE / 2);
        }
      }
      ctx.fillStyle = hatch;
      for (const b of lane.blends) ctx.fillRect(x(b.start), top, x(b.end) - x(b.start), LANE);
    });
    const bottom = FLAGS + this.layers.length * (LANE + GAP);
    ctx.strokeStyle = "#3a4458";
    ctx.fillStyle = "#93a0b5";
    ctx.textAlign = "center";
    for (let t = Math.ceil(Math.max(from, 0) / 5) * 5; t <= this.now; t += 5) {
      ctx.beginPath();
      ctx.moveTo(x(t), FLAGS);
      ctx.lineTo(x(t), bottom);
      ctx.stroke();
      ctx.fillText(`${t} s`, x(t), bottom + AXIS / 2);
    }
    const flags = this.commands.filter((c) => c.time >= from);
    ctx.textAlign = "left";
    flags.forEach((c, i) => {
      const cx = x(c.time);
      ctx.strokeStyle = "#f97316";
      ctx.beginPath();
      ctx.moveTo(cx, 2);
      ctx.lineTo(cx, bottom);
      ctx.stroke();
      const next = i + 1 < flags.length ? x(flags[i + 1].time) : w;
      ctx.fillStyle = "#fdba74";
      ctx.fillText(elided(ctx, c.text, next - cx - 6), cx + 3, FLAGS / 2);
    });
    if (this.held !== null) {
      ctx.fillStyle = "#ffffff";
      ctx.fillRect(x(this.held) - 1, 0, 2, bottom);
    }
  }

  hatch(ctx) {
    if (!this.pattern) {
      const tile = document.createElement("canvas");
      tile.width = tile.height = 6;
      const t = tile.getContext("2d");
      t.strokeStyle = "rgba(16, 20, 27, 0.55)";
      t.lineWidth = 1.5;
      t.beginPath();
      t.moveTo(0, 6);
      t.lineTo(6, 0);
      t.stroke();
      this.pattern = ctx.createPattern(tile, "repeat");
    }
    return this.pattern;
  }
}

/** Neighbours showing the same clip the same way as one segment (a loop is one bar). */
function merged(segments) {
  const out = [];
  for (const s of segments.sort((a, b) => a.start - b.start)) {
    if (s.end <= s.start) continue;
    const last = out[out.length - 1];
    if (last && last.clip === s.clip && last.own === s.own && Math.abs(last.end - s.start) < 1e-9) last.end = s.end;
    else out.push({ ...s });
  }
  return out;
}
