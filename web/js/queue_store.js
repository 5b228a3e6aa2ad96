// The phone's upload queue kept across reloads: the positions waiting for the server, in
// IndexedDB (database "tofu-queue", object store "positions"), each tagged with the
// registration it was queued under (`reg`: the device id of localStorage "tofu.device", or
// '' while the phone had none). app.js keeps the queue in memory as before and writes its
// changes here in batches; this module only stores, loads and deletes.
//
// A record is the position as it is uploaded ({t, x, y, cov, source, steps}) plus `reg`. Its
// key is [t, x, y], the identity the server dedupes a position by (a device's position at the
// same time and place is stored once, server/src/serve/store.rs WriteOp::Positions), so that
// the page deletes an accepted position by what it sent, without a hidden id.

const DB_NAME = 'tofu-queue';
const STORE = 'positions';
const VERSION = 1;
/** How long opening the database may take before the page gives up on it, ms (a browser
 * that never answers the open, e.g. one blocked by another tab's old version). */
export const OPEN_TIMEOUT_MS = 5000;

/** A transaction's end: resolves when committed, rejects with its error when it fails or
 * aborts (QuotaExceededError among them). */
function committed(tx) {
  const end = new Promise((resolve, reject) => {
    tx.oncomplete = () => resolve();
    tx.onerror = () => reject(tx.error ?? new Error('IndexedDB transaction failed'));
    tx.onabort = () => reject(tx.error ?? new Error('IndexedDB transaction aborted'));
  });
  end.catch(() => { /* the caller's await gets it; one that threw before awaiting leaves none unhandled */ });
  return end;
}

/** The key of position `p`, or null when it cannot be one (a coordinate that is no number:
 * the server would refuse it anyway). */
export function keyOf(p) {
  return [p.t, p.x, p.y].every(Number.isFinite) ? [p.t, p.x, p.y] : null;
}

export class QueueStore {
  constructor(db) { this.db = db; }

  /** The positions queued under registration `reg` or under none (''), oldest first (key
   * order: by time), as plain positions without their tag. The records of any other
   * registration (one the page no longer holds: forgotten, or dropped by a server that lost
   * it) are deleted in the same transaction and only counted (`discarded`). */
  async load(reg) {
    const tx = this.db.transaction(STORE, 'readwrite');
    const end = committed(tx);
    const store = tx.objectStore(STORE);
    const positions = [];
    let discarded = 0;
    // Read (in key order: by time) and sorted out inside the request's callback, while the
    // transaction is active.
    const rq = store.getAll();
    rq.onsuccess = () => {
      for (const rec of rq.result) {
        if (rec.reg === reg || rec.reg === '') {
          const { reg: _tag, ...p } = rec;
          positions.push(p);
        } else {
          store.delete(keyOf(rec));
          discarded += 1;
        }
      }
    };
    await end;
    return { positions, discarded };
  }

  /** In one transaction: stores `puts` ({reg, position} each) and then deletes the
   * positions `dels` (so that a position queued and accepted between two writes goes). */
  async write(puts, dels) {
    const tx = this.db.transaction(STORE, 'readwrite');
    const end = committed(tx);
    const store = tx.objectStore(STORE);
    for (const { reg, p } of puts) {
      if (keyOf(p)) store.put({ ...p, reg });
    }
    for (const p of dels) {
      const k = keyOf(p);
      if (k) store.delete(k);
    }
    await end;
  }

  /** Deletes every queued position, of whatever registration (Settings → Forget). */
  async clear() {
    const tx = this.db.transaction(STORE, 'readwrite');
    const end = committed(tx);
    tx.objectStore(STORE).clear();
    await end;
  }
}

/** Opens the queue's database; resolves to a QueueStore, rejects with why it cannot
 * (no IndexedDB, private mode, a security error, no answer within `timeout_ms`). */
export function openQueueStore({ name = DB_NAME, timeout_ms = OPEN_TIMEOUT_MS } = {}) {
  return new Promise((resolve, reject) => {
    let settled = false;
    const fail = (e) => { if (!settled) { settled = true; clearTimeout(timer); reject(e); } };
    const timer = setTimeout(() => fail(new Error(`IndexedDB did not open within ${timeout_ms / 1000} s`)), timeout_ms);
    let rq;
    try {
      if (typeof indexedDB === 'undefined' || !indexedDB) throw new Error('this browser has no IndexedDB');
      rq = indexedDB.open(name, VERSION);
    } catch (e) { fail(e); return; }
    rq.onupgradeneeded = () => {
      const db = rq.result;
      if (!db.objectStoreNames.contains(STORE)) db.createObjectStore(STORE, { keyPath: ['t', 'x', 'y'] });
    };
    rq.onsuccess = () => {
      const db = rq.result;
      if (settled) { db.close(); return; } // given up on meanwhile
      settled = true;
      clearTimeout(timer);
      // A later version opened by another tab: let it upgrade (this tab's writes then fail,
      // and it goes on on its memory queue).
      db.onversionchange = () => db.close();
      resolve(new QueueStore(db));
    };
    rq.onerror = () => fail(rq.error ?? new Error('IndexedDB open failed'));
  });
}
