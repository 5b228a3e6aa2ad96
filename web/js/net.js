// The REST client (DESIGN.md "REST API"): device registration, on-demand fixes, position
// reports. Counts requests and bytes both ways.

/** How long a registration may take, ms: it is a phone's first request, often on a slow
 * network or to a server just started (a review saw one answer in 6 s, past 5 s). */
export const REGISTER_TIMEOUT_MS = 15000;

/** A phone clock this far off the server's is corrected, ms; one within CLOCK_SAME_MS is
 * taken as right (the Date header has 1 s steps), and between the two the last choice stays. */
const CLOCK_OFF_MS = 5000;
const CLOCK_SAME_MS = 2000;
/** localStorage key of the clock offset learnt last (ms). */
const CLOCK_KEY = 'tofu.clock_offset_ms';
/** localStorage key of this phone's registration ({id, token}). */
const DEVICE_KEY = 'tofu.device';

export class Api {
  constructor(base) {
    this.base = base || new URL('./', location.href).href;
    this.device = null;
    /** The registration in flight, if any (see `register`). */
    this.registering = null;
    this.requests = 0;
    this.bytes = 0;
    /** Server clock − phone clock, ms, from the answers' Date headers (0 while the phone's
     * clock is right): the server refuses position times more than 300 s ahead of its own,
     * so a phone whose clock ran fast lost every report (a known limit until December 2026). */
    this.clockOffset_ms = Number(localStorage.getItem(CLOCK_KEY)) || 0; // the last page's, until an answer
    /** Whether an answer of this page has told the server's clock yet. */
    this.clockKnown = false;
  }

  /** Learns the clock offset from an answer's Date header, read between `sent_ms` and now
   * (phone clock): the header's second is taken at its middle, the answer at the round
   * trip's. */
  learnClock(date, sent_ms) {
    const server_ms = Date.parse(date ?? '');
    if (!Number.isFinite(server_ms)) return;
    this.clockKnown = true;
    const off = server_ms + 500 - (sent_ms + Date.now()) / 2;
    // The offset kept moves only when an answer puts it more than CLOCK_SAME_MS away, and it
    // is kept for the next page: every answer's own (±0.5 s) moved it, so a position re-sent
    // after a reload went out at another time, and the server, which skips a position at the
    // same time and place, stored it twice.
    let next = this.clockOffset_ms;
    if (Math.abs(off) > CLOCK_OFF_MS) { if (Math.abs(off - next) > CLOCK_SAME_MS) next = off; }
    else if (Math.abs(off) < CLOCK_SAME_MS) next = 0;
    if (next !== this.clockOffset_ms) {
      this.clockOffset_ms = next;
      try { localStorage.setItem(CLOCK_KEY, String(next)); } catch { /* kept for this page only */ }
    }
  }

  url(path) { return new URL(path, this.base).href; }

  /** fetch with a timeout, counting the request and both bodies (+ a rough header size).
   * A request that ran out of time rejects with an Error whose `timeout` is true (its
   * message "no answer within N s"), so that callers can tell a slow server from none. */
  async call(path, { method = 'GET', body, timeout_ms = 5000, auth = true } = {}) {
    const ctl = new AbortController();
    const timer = setTimeout(() => ctl.abort(), timeout_ms);
    const headers = { 'content-type': 'application/json' };
    if (auth && this.device) headers.authorization = `Bearer ${this.device.token}`;
    const text = body === undefined ? undefined : JSON.stringify(body);
    this.requests++;
    this.bytes += (text ? text.length : 0) + 200;
    const sent_ms = Date.now();
    try {
      const res = await fetch(this.url(path), { method, body: text, headers, signal: ctl.signal, cache: 'no-store' });
      this.learnClock(res.headers.get('date'), sent_ms);
      const reply = await res.text();
      this.bytes += reply.length + 150;
      let json = null;
      try { json = reply ? JSON.parse(reply) : null; } catch { /* not JSON */ }
      // Retry-After in seconds (a 429 or 503 names it); NaN when absent or a date.
      const retryAfter_s = Number(res.headers.get('retry-after') ?? NaN);
      return { status: res.status, ok: res.ok, json, retryAfter_s };
    } catch (e) {
      if (ctl.signal.aborted) throw Object.assign(new Error(`no answer within ${timeout_ms / 1000} s`), { timeout: true });
      throw e;
    } finally { clearTimeout(timer); }
  }

  /** Registers this phone once (kept in localStorage): {id, token}. Calls made while one
   * registration is in flight share it: two would leave an orphaned device on the server
   * (counted against its device limit) and the later answer would win. */
  register() {
    if (!this.registering) {
      this.registering = this.registerOnce().finally(() => { this.registering = null; });
    }
    return this.registering;
  }

  async registerOnce() {
    const saved = this.saved();
    if (saved) this.device = saved;
    if (this.device && this.device.id) return this.device;
    const r = await this.call('api/v1/devices', { method: 'POST', body: {}, auth: false, timeout_ms: REGISTER_TIMEOUT_MS });
    if (r.status !== 201 && r.status !== 200) {
      // The server answered: say what it said (a 429 names the limit), not "no server".
      const why = r.json && typeof r.json.error === 'string' ? `: ${r.json.error}` : '';
      throw Object.assign(new Error(`registration refused (HTTP ${r.status}${why})`), { status: r.status });
    }
    if (!r.json || !r.json.id || !r.json.token) throw new Error('registration answer has no id/token');
    this.device = { id: r.json.id, token: r.json.token };
    localStorage.setItem(DEVICE_KEY, JSON.stringify(this.device));
    return this.device;
  }

  /** The registration saved on this phone ({id, token} from localStorage), or null; the
   * network is not asked. */
  saved() {
    try {
      const d = JSON.parse(localStorage.getItem(DEVICE_KEY) || 'null');
      return d && d.id && d.token ? d : null;
    } catch { return null; }
  }

  /** Drops the saved device, so that the next request registers anew. */
  dropDevice() { localStorage.removeItem(DEVICE_KEY); this.device = null; }

  /** Asks the server to forget this phone (DELETE /api/v1/devices/{id}): its token, fixes,
   * positions and echoes go there, and the saved device here. Resolves to the HTTP status
   * (0: no device registered; 401/404: the server had already forgotten it). */
  async forget() {
    if (!this.device) this.device = this.saved();
    if (!this.device || !this.device.id) { this.device = null; return 0; }
    const r = await this.call(`api/v1/devices/${encodeURIComponent(this.device.id)}`, { method: 'DELETE' });
    if (r.status === 204 || r.status === 401 || r.status === 404) this.dropDevice();
    return r.status;
  }

  /** Asks for a fix. Resolves to {kind: 'fix'|'ranges'|'none', body, sent_ms, received_ms}. */
  async fix(timeout_ms) {
    const sent_ms = performance.now();
    const r = await this.call(`api/v1/devices/${encodeURIComponent(this.device.id)}/fixes`,
      { method: 'POST', body: {}, timeout_ms }); // no `t`: a phone clock off by minutes still gets fixes
    const received_ms = performance.now();
    if (r.status === 200 && r.json && r.json.fix) return { kind: 'fix', body: r.json, sent_ms, received_ms };
    if (r.status === 503 && r.json && Array.isArray(r.json.ranges) && r.json.ranges.length) return { kind: 'ranges', body: r.json, sent_ms, received_ms };
    // The server no longer knows this device (forgotten, or another server): register anew.
    if (r.status === 401 || r.status === 403 || r.status === 404) this.dropDevice();
    return { kind: 'none', status: r.status, body: r.json, sent_ms, received_ms };
  }

  /** Reports fused positions (batched) for the admin map; their times (Unix s by the
   * phone's clock) go out on the server's clock. */
  async positions(batch) {
    // A page that has had no answer yet learns the server's clock first (one small GET): a
    // queue restored after a reload goes out before any other request, and a phone 10
    // minutes fast sent it on its own clock, which the server refuses past 300 s ahead.
    if (!this.clockKnown) {
      try { await this.call('healthz', { auth: false }); } catch { /* the upload below fails alike */ }
    }
    const off_s = this.clockOffset_ms / 1000;
    const positions = off_s ? batch.map((p) => ({ ...p, t: p.t + off_s })) : batch;
    return this.call(`api/v1/devices/${encodeURIComponent(this.device.id)}/positions`, { method: 'POST', body: { positions } });
  }
}
