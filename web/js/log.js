// The session log: every line the page would export as TRACE.jsonl (DESIGN.md trace format),
// kept in a bounded amount of memory.
//
// Most lines are motion samples of one fixed shape ({t, type, x, y, z} for accel, gyro and
// mag; {t, type, quat} for orientation), a few hundred a second. Kept as JSON strings they
// cost ~230 B each (the text, a header, a slot: Node 20, `session-log.test.mjs`), so the old
// cap of 300,000 lines lasted ~16 min of the demo walk (313 lines/s, a review). Here such a
// sample is a row of six doubles in a block of a Float64Array (48 B), and its line is written
// again only on export:
// JSON.stringify of the same doubles in the same key order gives the same text, so the export
// is byte for byte what a log of strings would have held. Anything else (ranges, GPS, truth,
// a sample with a non-finite value or another shape) is kept as its string.

const BLOCK_ROWS = 4096;
const COLS = 6; // t, code, v0..v3
/** Codes of the compact shapes; a string line has code −1. */
const VEC_TYPES = ['accel', 'gyro', 'mag'];
const ORIENTATION = 3;

/** The compact code of `obj`, or −1 when it must be kept as a string. */
function codeOf(obj) {
  const keys = Object.keys(obj);
  if (keys[0] !== 't' || keys[1] !== 'type' || !Number.isFinite(obj.t)) return -1;
  const vec = VEC_TYPES.indexOf(obj.type);
  if (vec >= 0) {
    return keys.length === 5 && keys[2] === 'x' && keys[3] === 'y' && keys[4] === 'z'
      && Number.isFinite(obj.x) && Number.isFinite(obj.y) && Number.isFinite(obj.z) ? vec : -1;
  }
  if (obj.type === 'orientation' && keys.length === 3 && Array.isArray(obj.quat) && obj.quat.length === 4
    && obj.quat.every(Number.isFinite)) return ORIENTATION;
  return -1;
}

export class SessionLog {
  /** `maxLines`: past it the oldest tenth is dropped at once (cheap on average). */
  constructor(maxLines) {
    this.maxLines = maxLines;
    this.blocks = [];   // Float64Array(BLOCK_ROWS × COLS) each
    this.head = 0;      // first live row of blocks[0]
    this.tail = 0;      // rows used in the last block
    this.strings = [];  // the string lines, oldest first, in row order
    this.stringHead = 0; // strings[0..stringHead] are dropped
    this.dropped = 0;
  }

  /** Lines held. */
  get length() {
    return this.blocks.length === 0 ? 0 : (this.blocks.length - 1) * BLOCK_ROWS + this.tail - this.head;
  }

  /** Appends one trace line (an object that JSON.stringify writes as it stands). */
  push(obj) {
    if (this.blocks.length === 0 || this.tail === BLOCK_ROWS) {
      this.blocks.push(new Float64Array(BLOCK_ROWS * COLS));
      this.tail = 0;
    }
    const b = this.blocks[this.blocks.length - 1];
    const o = this.tail * COLS;
    const code = codeOf(obj);
    b[o] = Number.isFinite(obj.t) ? obj.t : NaN;
    b[o + 1] = code;
    if (code === ORIENTATION) {
      b[o + 2] = obj.quat[0]; b[o + 3] = obj.quat[1]; b[o + 4] = obj.quat[2]; b[o + 5] = obj.quat[3];
    } else if (code >= 0) {
      b[o + 2] = obj.x; b[o + 3] = obj.y; b[o + 4] = obj.z;
    } else {
      this.strings.push(JSON.stringify(obj));
    }
    this.tail++;
    const max = Math.max(1, this.maxLines);
    if (this.length > max) this.dropOldest(this.length - max + Math.floor(max / 10));
  }

  dropOldest(n) {
    for (let k = 0; k < n && this.length > 0; k++) {
      if (this.blocks[0][this.head * COLS + 1] < 0) this.stringHead++;
      this.head++;
      if (this.head === BLOCK_ROWS || (this.blocks.length === 1 && this.head === this.tail)) {
        this.blocks.shift();
        this.head = 0;
        if (this.blocks.length === 0) this.tail = 0;
      }
      this.dropped++;
    }
    // Release the dropped strings now and then, not one shift per line.
    if (this.stringHead > 1024 || this.stringHead === this.strings.length) {
      this.strings.splice(0, this.stringHead);
      this.stringHead = 0;
    }
  }

  /** The text of the row at offset `o` of block `b` (`string`: its string line). */
  static text(b, o, string) {
    const t = b[o], code = b[o + 1];
    if (code === ORIENTATION) return JSON.stringify({ t, type: 'orientation', quat: [b[o + 2], b[o + 3], b[o + 4], b[o + 5]] });
    if (code >= 0) return JSON.stringify({ t, type: VEC_TYPES[code], x: b[o + 2], y: b[o + 3], z: b[o + 4] });
    return string;
  }

  /** Every line's place, in the order logged: [block, row offset in it, block index, row,
   * index of its string line (−1 for a compact row)]. */
  *rows() {
    let s = this.stringHead;
    for (let i = 0; i < this.blocks.length; i++) {
      const b = this.blocks[i];
      const end = i === this.blocks.length - 1 ? this.tail : BLOCK_ROWS;
      for (let r = i === 0 ? this.head : 0; r < end; r++) {
        const o = r * COLS;
        yield [b, o, i, r, b[o + 1] < 0 ? s++ : -1];
      }
    }
  }

  /** The lines in the order they were logged: [t (NaN when absent), text]. */
  *entries() {
    for (const [b, o, , , s] of this.rows()) yield [b[o], SessionLog.text(b, o, this.strings[s])];
  }

  /** Every line, in the order logged. */
  lines() { return Array.from(this.entries(), (e) => e[1]); }

  /** Every line sorted by t (stable: lines of one time keep their order; a late range line,
   * logged at its measurement time, is sorted in). A line without a finite t goes last. */
  sortedLines() { return Array.from(this.sortedTexts()); }

  /** The lines of `sortedLines`, written one at a time: the sort holds 16 B a line (its time,
   * where it is, its string's index), not every line's text at once (an export of the full
   * 800,000-line log had built them all, ~9× the log's memory, and taken seconds). */
  *sortedTexts() {
    const n = this.length;
    const t = new Float64Array(n), at = new Uint32Array(n), str = new Int32Array(n);
    let k = 0;
    for (const [b, o, i, r, s] of this.rows()) {
      t[k] = Number.isFinite(b[o]) ? b[o] : Infinity; at[k] = i * BLOCK_ROWS + r; str[k] = s; k++;
    }
    const order = new Uint32Array(n);
    let sorted = true;
    for (let j = 0; j < n; j++) { order[j] = j; if (j > 0 && t[j] < t[j - 1]) sorted = false; }
    // Mostly in order already (only late range lines are not); Infinity − Infinity is NaN,
    // which falls through to the index, as equal times do.
    if (!sorted) order.sort((a, b) => t[a] - t[b] || a - b);
    for (const j of order) {
      const b = this.blocks[Math.floor(at[j] / BLOCK_ROWS)];
      yield SessionLog.text(b, (at[j] % BLOCK_ROWS) * COLS, str[j] >= 0 ? this.strings[str[j]] : undefined);
    }
  }

  /** The export: `sortedTexts` joined in strings of at most `per` lines, each line ending in
   * a newline (a single string of a long session's ~100 MB could fail on a phone). */
  *sortedParts(per = 10000) {
    let part = [];
    for (const line of this.sortedTexts()) {
      part.push(line);
      if (part.length === per) { yield `${part.join('\n')}\n`; part = []; }
    }
    if (part.length) yield `${part.join('\n')}\n`;
  }
}
