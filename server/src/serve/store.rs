//! Storage behind a trait ([`Store`]), with the embedded SQLite implementation
//! ([`SqliteStore`]: WAL, `synchronous=FULL`, schema migrations by `PRAGMA user_version`).
//!
//! Writes go through one writer thread that groups whatever is queued into one transaction
//! (group commit) and acknowledges each write only after COMMIT returned: a 2xx that
//! waited for its acknowledgement means the rows are on disk. Each write runs in its own
//! SAVEPOINT, so one failing write never takes the others of the group with it, and a
//! batch is stored whole or not at all.

use std::sync::{Arc, Mutex};

use rusqlite::{params, Connection, OptionalExtension};
use tokio::sync::{mpsc, oneshot};

/// One raw ToF echo as the thesis's MySQL table kept it (anchor, device, time, rate, cycles).
#[derive(Debug, Clone, PartialEq)]
pub struct EchoRow {
    /// Anchor id.
    pub anchor: String,
    /// Device id.
    pub device: String,
    /// Unix time, s.
    pub t: f64,
    /// PHY rate, Mb/s.
    pub rate_mbps: f64,
    /// Round trip in clock cycles.
    pub cycles: f64,
    /// `upload` (an anchor posted it) or `virtual` (the demo testbed made it).
    pub source: &'static str,
    /// Ranging cycle it answered, if any.
    pub cycle: Option<u64>,
}

/// A device registration.
#[derive(Debug, Clone, PartialEq)]
pub struct DeviceRow {
    /// Device id.
    pub id: String,
    /// SHA-256 of its token.
    pub token_hash: String,
    /// Unix time of registration, s.
    pub created_t: f64,
}

/// An anchor registration.
#[derive(Debug, Clone, PartialEq)]
pub struct AnchorRow {
    /// Anchor id.
    pub id: String,
    /// SHA-256 of its token.
    pub token_hash: String,
    /// Position, site m, when registered with one.
    pub xyz: Option<(f64, f64, f64)>,
    /// Unix time of registration, s.
    pub created_t: f64,
}

/// The outcome of one ranging cycle (a fix, or the reason there was none).
#[derive(Debug, Clone, PartialEq)]
pub struct FixRow {
    /// Device id.
    pub device: String,
    /// Ranging cycle id.
    pub cycle: u64,
    /// Unix times: request, measurement (median of the echoes used), response, s.
    pub t_request: f64,
    /// See `t_request`.
    pub t_measured: f64,
    /// See `t_request`.
    pub t_response: f64,
    /// Position and covariance when a fix was computed.
    pub fix: Option<(f64, f64, [[f64; 2]; 2])>,
    /// Anchors the fix used.
    pub anchors_used: Vec<String>,
    /// Per-anchor ranges as JSON (the response's `ranges`).
    pub ranges_json: String,
    /// Echoes requested from the anchors in this cycle (ranging traffic).
    pub echoes: u64,
    /// Why no fix, when none.
    pub error: Option<String>,
}

/// A fused position a phone reported.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PositionRow {
    /// Unix time, s.
    pub t: f64,
    /// Site m.
    pub x: f64,
    /// Site m.
    pub y: f64,
    /// Covariance, m².
    pub cov_xx: f64,
    /// Covariance, m².
    pub cov_xy: f64,
    /// Covariance, m².
    pub cov_yy: f64,
}

/// A speed/heading report.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MotionRow {
    /// Unix time, s.
    pub t: f64,
    /// Speed, m/s.
    pub speed_mps: Option<f64>,
    /// Site heading (bearing), rad.
    pub heading_rad: Option<f64>,
}

/// A device's stored history.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Track {
    /// Ranging cycles in time order (fixes and failures).
    pub fixes: Vec<FixRow>,
    /// Reported positions in time order.
    pub positions: Vec<PositionRow>,
    /// Echoes requested for this device over all cycles.
    pub echoes_requested: u64,
    /// True when older rows at or after `since` were left out by the limit (of fixes, or of
    /// positions).
    pub truncated: bool,
}

/// A write, acknowledged once committed.
#[derive(Debug, Clone)]
pub enum WriteOp {
    /// Register a device.
    Device(DeviceRow),
    /// Register (or re-key) an anchor.
    Anchor(AnchorRow),
    /// A batch of echoes: all or nothing.
    Echoes(Vec<EchoRow>),
    /// A cycle's outcome with the virtual echoes it ranged.
    Fix(FixRow, Vec<EchoRow>),
    /// Reported positions.
    Positions(String, Vec<PositionRow>),
    /// Motion reports.
    Motion(String, Vec<MotionRow>),
    /// A device forgotten (`DELETE /api/v1/devices/{id}`): its row and every row about it
    /// (fixes, positions, motion, echoes) deleted in one transaction. Fixes, positions and
    /// motion of a device that is not registered are dropped by the writer, so a request
    /// still in flight when its device is forgotten stores nothing after it.
    ForgetDevice(String),
    /// Nothing: acknowledged once every write queued before it is committed, so a read that
    /// follows it sees them (read-your-writes for writes that were not awaited).
    Barrier,
    /// The site replaced (`PUT /api/v1/site`): its JSON and time (Unix s). It becomes the
    /// site the server starts with; registered anchors it no longer has are deleted (their
    /// tokens die), and the others take their positions from it.
    Site {
        /// The site file's JSON.
        json: String,
        /// When it was put, Unix s.
        t: f64,
        /// Ids of the anchors in it.
        anchors: Vec<String>,
    },
}

/// Error text of a failed store call.
pub type StoreError = String;

/// What a committed write did that its op alone does not say.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Written {
    /// Rows of a [`WriteOp::Echoes`] or [`WriteOp::Positions`] batch not inserted because the
    /// table already holds them, or the batch held them twice (a batch sent again after a lost
    /// answer, an echo's even once its ranging cycle closed).
    pub already_stored: usize,
    /// Of those, the echoes (indices into the [`WriteOp::Echoes`] batch) given a ranging
    /// cycle that the table holds under another cycle or none: an old measurement retried
    /// into a later cycle, which it must not join. One held under the same cycle is not
    /// listed: a first upload whose request went away stored it, and the cycle may use it.
    pub held_under_other_cycle: Vec<usize>,
}

/// The storage the handlers use; SQLite now, another database later.
pub trait Store: Send + Sync {
    /// Queues a write; the receiver resolves once it is committed (or failed).
    fn write(&self, op: WriteOp) -> oneshot::Receiver<Result<Written, StoreError>>;
    /// All devices.
    fn devices(&self) -> Result<Vec<DeviceRow>, StoreError>;
    /// All registered anchors.
    fn anchors(&self) -> Result<Vec<AnchorRow>, StoreError>;
    /// A device's history since `since_t` (Unix s), at most `limit` rows of each kind (latest).
    fn track(&self, device: &str, since_t: f64, limit: usize) -> Result<Track, StoreError>;
    /// Stored echoes, optionally of one anchor, in insertion order.
    fn echoes(&self, anchor: Option<&str>) -> Result<Vec<EchoRow>, StoreError>;
    /// Largest cycle id stored (0 when none).
    fn max_cycle(&self) -> Result<u64, StoreError>;
    /// The site last put (its JSON and time, Unix s), if any.
    fn site(&self) -> Result<Option<(String, f64)>, StoreError>;
}

/// Schema migrations, applied in order; `PRAGMA user_version` is the number applied.
const MIGRATIONS: &[&str] = &[
    r#"
CREATE TABLE devices (
    id TEXT PRIMARY KEY, token_hash TEXT NOT NULL UNIQUE, created_t REAL NOT NULL);
CREATE TABLE anchors (
    id TEXT PRIMARY KEY, token_hash TEXT NOT NULL UNIQUE, x REAL, y REAL, z REAL,
    created_t REAL NOT NULL);
CREATE TABLE tof_echoes (
    id INTEGER PRIMARY KEY, anchor TEXT NOT NULL, device TEXT NOT NULL, t REAL NOT NULL,
    rate_mbps REAL NOT NULL, cycles REAL NOT NULL, source TEXT NOT NULL, cycle INTEGER);
CREATE INDEX tof_echoes_device_t ON tof_echoes (device, t);
CREATE TABLE fixes (
    id INTEGER PRIMARY KEY, device TEXT NOT NULL, cycle INTEGER NOT NULL,
    t_request REAL NOT NULL, t_measured REAL NOT NULL, t_response REAL NOT NULL,
    x REAL, y REAL, cov_xx REAL, cov_xy REAL, cov_yy REAL,
    anchors_used TEXT NOT NULL, ranges TEXT NOT NULL, echoes INTEGER NOT NULL, error TEXT);
CREATE INDEX fixes_device_t ON fixes (device, t_response);
CREATE TABLE positions (
    id INTEGER PRIMARY KEY, device TEXT NOT NULL, t REAL NOT NULL, x REAL NOT NULL,
    y REAL NOT NULL, cov_xx REAL NOT NULL, cov_xy REAL NOT NULL, cov_yy REAL NOT NULL);
CREATE INDEX positions_device_t ON positions (device, t);
CREATE TABLE motion (
    id INTEGER PRIMARY KEY, device TEXT NOT NULL, t REAL NOT NULL, speed_mps REAL,
    heading_rad REAL);
"#,
    r#"
CREATE TABLE site (
    id INTEGER PRIMARY KEY CHECK (id = 1), json TEXT NOT NULL, t REAL NOT NULL);
"#,
];

/// When a COMMIT returns (SQLite `synchronous` in WAL mode).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Durability {
    /// After the WAL is fsynced: a 2xx survives a power loss (one fsync per group commit).
    #[default]
    Full,
    /// After the WAL is written (fsync at checkpoints only): a 2xx survives the server being
    /// killed (SIGKILL, crash), not a power loss or kernel crash.
    Normal,
}

impl std::str::FromStr for Durability {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s {
            "full" => Ok(Durability::Full),
            "normal" => Ok(Durability::Normal),
            _ => Err(format!("unknown sync `{s}` (full, normal)")),
        }
    }
}

struct Job {
    op: WriteOp,
    done: oneshot::Sender<Result<Written, StoreError>>,
}

/// The embedded SQLite store.
pub struct SqliteStore {
    conn: Arc<Mutex<Connection>>,
    tx: mpsc::UnboundedSender<Job>,
}

fn e2s(e: rusqlite::Error) -> StoreError {
    e.to_string()
}

impl SqliteStore {
    /// Opens (creating and migrating) the database at `path` with `synchronous=FULL`;
    /// `:memory:` for a throwaway one.
    pub fn open(path: &str) -> Result<Self, StoreError> {
        Self::open_with(path, Durability::Full)
    }

    /// Opens with a chosen durability (see [`Durability`]).
    pub fn open_with(path: &str, sync: Durability) -> Result<Self, StoreError> {
        let conn = Connection::open(path).map_err(e2s)?;
        conn.busy_timeout(std::time::Duration::from_secs(10))
            .map_err(e2s)?;
        conn.pragma_update(None, "journal_mode", "WAL")
            .map_err(e2s)?;
        let level = match sync {
            Durability::Full => "FULL",
            Durability::Normal => "NORMAL",
        };
        conn.pragma_update(None, "synchronous", level)
            .map_err(e2s)?;
        conn.pragma_update(None, "foreign_keys", "ON")
            .map_err(e2s)?;
        migrate(&conn)?;
        let alive = Arc::new(std::sync::atomic::AtomicBool::new(true));
        if path != ":memory:" && !path.is_empty() {
            // Checkpoints run beside the writer (PASSIVE never blocks it), not inside a
            // commit, where they stalled whole groups of requests.
            conn.pragma_update(None, "wal_autocheckpoint", 0)
                .map_err(e2s)?;
            let ck = Connection::open(path).map_err(e2s)?;
            ck.busy_timeout(std::time::Duration::from_secs(10))
                .map_err(e2s)?;
            std::thread::Builder::new()
                .name("tofu-db-checkpoint".into())
                .spawn({
                    let alive = alive.clone();
                    move || checkpointer(ck, alive)
                })
                .map_err(|e| e.to_string())?;
        }
        let conn = Arc::new(Mutex::new(conn));
        let (tx, rx) = mpsc::unbounded_channel();
        let c2 = conn.clone();
        std::thread::Builder::new()
            .name("tofu-db-writer".into())
            .spawn(move || {
                writer(c2, rx);
                alive.store(false, std::sync::atomic::Ordering::Relaxed);
            })
            .map_err(|e| e.to_string())?;
        Ok(Self { conn, tx })
    }

    fn lock(&self) -> std::sync::MutexGuard<'_, Connection> {
        self.conn.lock().unwrap_or_else(|e| e.into_inner())
    }
}

fn migrate(conn: &Connection) -> Result<(), StoreError> {
    let v: i64 = conn
        .pragma_query_value(None, "user_version", |r| r.get(0))
        .map_err(e2s)?;
    for (i, sql) in MIGRATIONS.iter().enumerate().skip(v.max(0) as usize) {
        conn.execute_batch(&format!(
            "BEGIN; {sql}; PRAGMA user_version = {}; COMMIT;",
            i + 1
        ))
        .map_err(|e| format!("migration {}: {e}", i + 1))?;
    }
    Ok(())
}

/// Checkpoints the WAL into the database every 0.5 s, until the writer has stopped.
fn checkpointer(c: Connection, alive: Arc<std::sync::atomic::AtomicBool>) {
    while alive.load(std::sync::atomic::Ordering::Relaxed) {
        std::thread::sleep(std::time::Duration::from_millis(500));
        if let Err(e) = c.query_row("PRAGMA wal_checkpoint(PASSIVE)", [], |_| Ok(())) {
            tracing::warn!("WAL checkpoint failed: {e}");
        }
    }
}

/// The writer thread: group commit of everything queued.
fn writer(conn: Arc<Mutex<Connection>>, mut rx: mpsc::UnboundedReceiver<Job>) {
    while let Some(first) = rx.blocking_recv() {
        let mut jobs = vec![first];
        while jobs.len() < 512 {
            match rx.try_recv() {
                Ok(j) => jobs.push(j),
                Err(_) => break,
            }
        }
        let mut c = conn.lock().unwrap_or_else(|e| e.into_inner());
        let results: Vec<Result<Written, StoreError>> = match c.transaction() {
            Ok(mut tx) => {
                let mut res = Vec::with_capacity(jobs.len());
                for j in &jobs {
                    let r = tx.savepoint_with_name("op").map_err(e2s).and_then(|sp| {
                        let w = apply(&sp, &j.op).map_err(e2s)?;
                        sp.commit().map_err(e2s)?;
                        Ok(w)
                    });
                    res.push(r);
                }
                match tx.commit() {
                    Ok(()) => res,
                    Err(e) => {
                        let m = e.to_string();
                        jobs.iter().map(|_| Err(m.clone())).collect()
                    }
                }
            }
            Err(e) => jobs.iter().map(|_| Err(e.to_string())).collect(),
        };
        drop(c);
        for (j, r) in jobs.into_iter().zip(results) {
            let _ = j.done.send(r);
        }
    }
}

/// Rows per multi-row INSERT (7 parameters each, far below SQLite's limit).
const ECHO_CHUNK: usize = 64;

fn insert_echoes(c: &Connection, rows: &[EchoRow]) -> rusqlite::Result<()> {
    let sql = |n: usize| {
        let mut q = String::from(
            "INSERT INTO tof_echoes (anchor, device, t, rate_mbps, cycles, source, cycle) VALUES ",
        );
        for i in 0..n {
            if i > 0 {
                q.push(',');
            }
            q.push_str("(?,?,?,?,?,?,?)");
        }
        q
    };
    for chunk in rows.chunks(ECHO_CHUNK) {
        let mut st = c.prepare_cached(&sql(chunk.len()))?;
        let mut k = 1;
        for r in chunk {
            st.raw_bind_parameter(k, &r.anchor)?;
            st.raw_bind_parameter(k + 1, &r.device)?;
            st.raw_bind_parameter(k + 2, r.t)?;
            st.raw_bind_parameter(k + 3, r.rate_mbps)?;
            st.raw_bind_parameter(k + 4, r.cycles)?;
            st.raw_bind_parameter(k + 5, r.source)?;
            st.raw_bind_parameter(k + 6, r.cycle.map(|c| c as i64))?;
            k += 7;
        }
        st.raw_execute()?;
    }
    Ok(())
}

/// Inserts the uploaded echoes the table does not hold yet; returns how many it held, and
/// which of those (indices into `rows`) were given a cycle that the held row does not have
/// ([`Written::held_under_other_cycle`]). An echo is its anchor's measurement of (device, t,
/// rate, cycles): the same one again is a retried batch, whether or not its ranging cycle is
/// still open (the cycle's own check, `Cycles::add_uploaded`, only sees the echoes it holds).
/// The checks use the (device, t) index, so they cost one index probe per echo (two for a
/// held one that joined a cycle).
fn insert_new_echoes(c: &Connection, rows: &[EchoRow]) -> rusqlite::Result<(usize, Vec<usize>)> {
    let mut st = c.prepare_cached(
        "INSERT INTO tof_echoes (anchor, device, t, rate_mbps, cycles, source, cycle)
         SELECT ?1, ?2, ?3, ?4, ?5, ?6, ?7
         WHERE NOT EXISTS (SELECT 1 FROM tof_echoes WHERE device = ?2 AND t = ?3
                           AND anchor = ?1 AND rate_mbps = ?4 AND cycles = ?5)",
    )?;
    let mut same_cycle = c.prepare_cached(
        "SELECT 1 FROM tof_echoes WHERE device = ?2 AND t = ?3 AND anchor = ?1
           AND rate_mbps = ?4 AND cycles = ?5 AND cycle = ?6 LIMIT 1",
    )?;
    let mut held = 0;
    let mut other_cycle = Vec::new();
    for (i, r) in rows.iter().enumerate() {
        let cycle = r.cycle.map(|c| c as i64);
        let n = st.execute(params![
            r.anchor,
            r.device,
            r.t,
            r.rate_mbps,
            r.cycles,
            r.source,
            cycle
        ])?;
        if n > 0 {
            continue;
        }
        held += 1;
        if cycle.is_some()
            && !same_cycle.exists(params![
                r.anchor,
                r.device,
                r.t,
                r.rate_mbps,
                r.cycles,
                cycle
            ])?
        {
            other_cycle.push(i);
        }
    }
    Ok((held, other_cycle))
}

fn apply(c: &Connection, op: &WriteOp) -> rusqlite::Result<Written> {
    let about = match op {
        WriteOp::Fix(f, _) => Some(&f.device),
        WriteOp::Positions(d, _) | WriteOp::Motion(d, _) => Some(d),
        _ => None,
    };
    if let Some(device) = about {
        let registered = c
            .prepare_cached("SELECT 1 FROM devices WHERE id = ?1")?
            .exists(params![device])?;
        if !registered {
            // forgotten while its request was in flight (WriteOp::ForgetDevice)
            return Ok(Written::default());
        }
    }
    let mut written = Written::default();
    match op {
        WriteOp::ForgetDevice(id) => {
            for table in ["fixes", "positions", "motion", "tof_echoes"] {
                c.execute(
                    &format!("DELETE FROM {table} WHERE device = ?1"),
                    params![id],
                )?;
            }
            c.execute("DELETE FROM devices WHERE id = ?1", params![id])?;
        }
        WriteOp::Device(d) => {
            c.execute(
                "INSERT INTO devices (id, token_hash, created_t) VALUES (?1, ?2, ?3)",
                params![d.id, d.token_hash, d.created_t],
            )?;
        }
        WriteOp::Anchor(a) => {
            let (x, y, z) = match a.xyz {
                Some((x, y, z)) => (Some(x), Some(y), Some(z)),
                None => (None, None, None),
            };
            c.execute(
                "INSERT INTO anchors (id, token_hash, x, y, z, created_t)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6)
                 ON CONFLICT (id) DO UPDATE SET token_hash = excluded.token_hash,
                   x = coalesce(excluded.x, x), y = coalesce(excluded.y, y),
                   z = coalesce(excluded.z, z)",
                params![a.id, a.token_hash, x, y, z, a.created_t],
            )?;
        }
        WriteOp::Echoes(rows) => {
            (written.already_stored, written.held_under_other_cycle) = insert_new_echoes(c, rows)?;
        }
        WriteOp::Barrier => {}
        WriteOp::Site { json, t, anchors } => {
            c.execute(
                "INSERT INTO site (id, json, t) VALUES (1, ?1, ?2)
                 ON CONFLICT (id) DO UPDATE SET json = excluded.json, t = excluded.t",
                params![json, t],
            )?;
            let stored: Vec<String> = c
                .prepare("SELECT id FROM anchors")?
                .query_map([], |r| r.get(0))?
                .collect::<rusqlite::Result<_>>()?;
            for id in stored.iter().filter(|id| !anchors.contains(id)) {
                c.execute("DELETE FROM anchors WHERE id = ?1", params![id])?;
            }
            c.execute("UPDATE anchors SET x = NULL, y = NULL, z = NULL", [])?;
        }
        WriteOp::Fix(f, echoes) => {
            insert_echoes(c, echoes)?;
            let (x, y, cov) = match f.fix {
                Some((x, y, cov)) => (Some(x), Some(y), Some(cov)),
                None => (None, None, None),
            };
            c.prepare_cached(
                "INSERT INTO fixes (device, cycle, t_request, t_measured, t_response, x, y,
                   cov_xx, cov_xy, cov_yy, anchors_used, ranges, echoes, error)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14)",
            )?
            .execute(params![
                f.device,
                f.cycle as i64,
                f.t_request,
                f.t_measured,
                f.t_response,
                x,
                y,
                cov.map(|c| c[0][0]),
                cov.map(|c| c[0][1]),
                cov.map(|c| c[1][1]),
                f.anchors_used.join(","),
                f.ranges_json,
                f.echoes as i64,
                f.error
            ])?;
        }
        WriteOp::Positions(dev, rows) => {
            // A batch sent again (the phone re-sends one whose answer it did not get) is
            // stored once: a position the device already has, at the same time and place,
            // is skipped.
            let mut st = c.prepare_cached(
                "INSERT INTO positions (device, t, x, y, cov_xx, cov_xy, cov_yy)
                 SELECT ?1, ?2, ?3, ?4, ?5, ?6, ?7
                 WHERE NOT EXISTS (SELECT 1 FROM positions
                                   WHERE device = ?1 AND t = ?2 AND x = ?3 AND y = ?4)",
            )?;
            for p in rows {
                let n = st.execute(params![dev, p.t, p.x, p.y, p.cov_xx, p.cov_xy, p.cov_yy])?;
                written.already_stored += usize::from(n == 0);
            }
        }
        WriteOp::Motion(dev, rows) => {
            let mut st = c.prepare_cached(
                "INSERT INTO motion (device, t, speed_mps, heading_rad) VALUES (?1, ?2, ?3, ?4)",
            )?;
            for m in rows {
                st.execute(params![dev, m.t, m.speed_mps, m.heading_rad])?;
            }
        }
    }
    Ok(written)
}

impl Store for SqliteStore {
    fn write(&self, op: WriteOp) -> oneshot::Receiver<Result<Written, StoreError>> {
        let (done, rx) = oneshot::channel();
        if let Err(e) = self.tx.send(Job { op, done }) {
            let _ = e.0.done.send(Err("the database writer stopped".into()));
        }
        rx
    }

    fn devices(&self) -> Result<Vec<DeviceRow>, StoreError> {
        let c = self.lock();
        let mut st = c
            .prepare("SELECT id, token_hash, created_t FROM devices")
            .map_err(e2s)?;
        let rows = st
            .query_map([], |r| {
                Ok(DeviceRow {
                    id: r.get(0)?,
                    token_hash: r.get(1)?,
                    created_t: r.get(2)?,
                })
            })
            .map_err(e2s)?;
        rows.collect::<Result<_, _>>().map_err(e2s)
    }

    fn anchors(&self) -> Result<Vec<AnchorRow>, StoreError> {
        let c = self.lock();
        let mut st = c
            .prepare("SELECT id, token_hash, x, y, z, created_t FROM anchors")
            .map_err(e2s)?;
        let rows = st
            .query_map([], |r| {
                let (x, y, z): (Option<f64>, Option<f64>, Option<f64>) =
                    (r.get(2)?, r.get(3)?, r.get(4)?);
                Ok(AnchorRow {
                    id: r.get(0)?,
                    token_hash: r.get(1)?,
                    xyz: match (x, y) {
                        (Some(x), Some(y)) => Some((x, y, z.unwrap_or(0.0))),
                        _ => None,
                    },
                    created_t: r.get(5)?,
                })
            })
            .map_err(e2s)?;
        rows.collect::<Result<_, _>>().map_err(e2s)
    }

    fn track(&self, device: &str, since_t: f64, limit: usize) -> Result<Track, StoreError> {
        let c = self.lock();
        let lim = limit.min(100_000);
        // One row more than asked for tells whether the limit left any out.
        let ask = lim as i64 + 1;
        let mut st = c
            .prepare(
                "SELECT * FROM (SELECT cycle, t_request, t_measured, t_response, x, y, cov_xx,
                   cov_xy, cov_yy, anchors_used, ranges, echoes, error FROM fixes
                 WHERE device = ?1 AND t_response >= ?2 ORDER BY t_response DESC LIMIT ?3)
                 ORDER BY t_response",
            )
            .map_err(e2s)?;
        let mut fixes = st
            .query_map(params![device, since_t, ask], |r| {
                let x: Option<f64> = r.get(4)?;
                let y: Option<f64> = r.get(5)?;
                let cxx: Option<f64> = r.get(6)?;
                let cxy: Option<f64> = r.get(7)?;
                let cyy: Option<f64> = r.get(8)?;
                let used: String = r.get(9)?;
                let fix = match (x, y, cxx, cxy, cyy) {
                    (Some(x), Some(y), Some(a), Some(b), Some(d)) => Some((x, y, [[a, b], [b, d]])),
                    _ => None,
                };
                Ok(FixRow {
                    device: device.to_string(),
                    cycle: r.get::<_, i64>(0)? as u64,
                    t_request: r.get(1)?,
                    t_measured: r.get(2)?,
                    t_response: r.get(3)?,
                    fix,
                    anchors_used: used
                        .split(',')
                        .filter(|s| !s.is_empty())
                        .map(str::to_string)
                        .collect(),
                    ranges_json: r.get(10)?,
                    echoes: r.get::<_, i64>(11)? as u64,
                    error: r.get(12)?,
                })
            })
            .map_err(e2s)?
            .collect::<Result<Vec<_>, _>>()
            .map_err(e2s)?;
        let mut st = c
            .prepare(
                "SELECT * FROM (SELECT t, x, y, cov_xx, cov_xy, cov_yy FROM positions
                 WHERE device = ?1 AND t >= ?2 ORDER BY t DESC LIMIT ?3) ORDER BY t",
            )
            .map_err(e2s)?;
        let mut positions = st
            .query_map(params![device, since_t, ask], |r| {
                Ok(PositionRow {
                    t: r.get(0)?,
                    x: r.get(1)?,
                    y: r.get(2)?,
                    cov_xx: r.get(3)?,
                    cov_xy: r.get(4)?,
                    cov_yy: r.get(5)?,
                })
            })
            .map_err(e2s)?
            .collect::<Result<Vec<_>, _>>()
            .map_err(e2s)?;
        let echoes_requested: i64 = c
            .query_row(
                "SELECT coalesce(sum(echoes), 0) FROM fixes WHERE device = ?1",
                params![device],
                |r| r.get(0),
            )
            .map_err(e2s)?;
        let truncated = fixes.len() > lim || positions.len() > lim;
        // The newest `lim` of each, in time order: the extra row is the oldest.
        if fixes.len() > lim {
            fixes.remove(0);
        }
        if positions.len() > lim {
            positions.remove(0);
        }
        Ok(Track {
            fixes,
            positions,
            echoes_requested: echoes_requested.max(0) as u64,
            truncated,
        })
    }

    fn echoes(&self, anchor: Option<&str>) -> Result<Vec<EchoRow>, StoreError> {
        let c = self.lock();
        let mut st = c
            .prepare(
                "SELECT anchor, device, t, rate_mbps, cycles, source, cycle FROM tof_echoes
                 WHERE ?1 IS NULL OR anchor = ?1 ORDER BY id",
            )
            .map_err(e2s)?;
        let rows = st
            .query_map(params![anchor], |r| {
                let src: String = r.get(5)?;
                Ok(EchoRow {
                    anchor: r.get(0)?,
                    device: r.get(1)?,
                    t: r.get(2)?,
                    rate_mbps: r.get(3)?,
                    cycles: r.get(4)?,
                    source: if src == "virtual" {
                        "virtual"
                    } else {
                        "upload"
                    },
                    cycle: r.get::<_, Option<i64>>(6)?.map(|c| c as u64),
                })
            })
            .map_err(e2s)?;
        rows.collect::<Result<_, _>>().map_err(e2s)
    }

    fn site(&self) -> Result<Option<(String, f64)>, StoreError> {
        let c = self.lock();
        c.query_row("SELECT json, t FROM site WHERE id = 1", [], |r| {
            Ok((r.get(0)?, r.get(1)?))
        })
        .optional()
        .map_err(e2s)
    }

    fn max_cycle(&self) -> Result<u64, StoreError> {
        let c = self.lock();
        let v: Option<i64> = c
            // Echoes too: a cycle that was abandoned (its request went away) left echoes
            // with its id but no fix row.
            .query_row(
                "SELECT max(m) FROM (SELECT max(cycle) AS m FROM fixes \
                 UNION ALL SELECT max(cycle) FROM tof_echoes)",
                [],
                |r| r.get(0),
            )
            .optional()
            .map_err(e2s)?
            .flatten();
        Ok(v.unwrap_or(0).max(0) as u64)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn echo(i: usize) -> EchoRow {
        EchoRow {
            anchor: "A1".into(),
            device: "d".into(),
            t: 1.7e9 + i as f64,
            rate_mbps: 11.0,
            cycles: 19050.0,
            source: "upload",
            cycle: None,
        }
    }

    #[tokio::test]
    async fn batch_is_all_or_nothing_and_migrations_are_idempotent() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("t.db");
        let s = SqliteStore::open(p.to_str().unwrap()).unwrap();
        s.write(WriteOp::Echoes((0..5).map(echo).collect()))
            .await
            .unwrap()
            .unwrap();
        // Duplicate device id: the second registration fails, alone.
        let d = DeviceRow {
            id: "d".into(),
            token_hash: "h".into(),
            created_t: 0.0,
        };
        s.write(WriteOp::Device(d.clone())).await.unwrap().unwrap();
        let r = s.write(WriteOp::Device(d));
        let ok = s.write(WriteOp::Echoes(vec![echo(9)]));
        assert!(r.await.unwrap().is_err());
        ok.await.unwrap().unwrap();
        assert_eq!(s.echoes(None).unwrap().len(), 6);
        drop(s);
        let s = SqliteStore::open(p.to_str().unwrap()).unwrap();
        assert_eq!(s.echoes(Some("A1")).unwrap().len(), 6);
        assert_eq!(s.devices().unwrap().len(), 1);
    }

    /// An echo the table holds (anchor, device, t, rate and cycles alike) is not inserted
    /// again, and the write says how many it skipped; one that differs in any of them is.
    #[tokio::test]
    async fn an_echo_already_stored_is_not_stored_again() {
        let s = SqliteStore::open(":memory:").unwrap();
        let w = s.write(WriteOp::Echoes(vec![echo(1), echo(2)]));
        assert_eq!(w.await.unwrap().unwrap().already_stored, 0);
        let mut other_rate = echo(1);
        other_rate.rate_mbps = 5.5;
        let mut other_anchor = echo(1);
        other_anchor.anchor = "A2".into();
        let mut later_cycle = echo(2);
        later_cycle.cycle = Some(9);
        let again = vec![echo(1), other_rate, other_anchor, later_cycle, echo(3)];
        let w = s.write(WriteOp::Echoes(again)).await.unwrap().unwrap();
        assert_eq!(w.already_stored, 2, "echo(1) and echo(2) again");
        // echo(2) was stored under another cycle than the one it now came with.
        assert_eq!(w.held_under_other_cycle, vec![3]);
        assert_eq!(s.echoes(None).unwrap().len(), 5);
        // Held under the cycle it comes with again: not listed (its cycle may use it).
        let mut cycled = echo(4);
        cycled.cycle = Some(9);
        let w = s
            .write(WriteOp::Echoes(vec![cycled.clone()]))
            .await
            .unwrap()
            .unwrap();
        assert_eq!(w, Written::default());
        let w = s
            .write(WriteOp::Echoes(vec![cycled]))
            .await
            .unwrap()
            .unwrap();
        assert_eq!((w.already_stored, w.held_under_other_cycle), (1, vec![]));
    }

    /// A cycle abandoned by its request leaves echoes with its id and no fix row: the next
    /// id after a restart is past it, so two cycles never share an id.
    #[tokio::test]
    async fn cycle_ids_count_echoes_of_abandoned_cycles() {
        let s = SqliteStore::open(":memory:").unwrap();
        assert_eq!(s.max_cycle().unwrap(), 0);
        let mut e = echo(1);
        e.cycle = Some(7);
        s.write(WriteOp::Echoes(vec![e])).await.unwrap().unwrap();
        assert_eq!(s.max_cycle().unwrap(), 7);
    }

    #[tokio::test]
    async fn a_barrier_waits_for_every_write_queued_before_it() {
        let s = SqliteStore::open(":memory:").unwrap();
        // Queue many batches without awaiting them (as the fix log is written), then a
        // barrier: once it resolves, a read sees all of them.
        for i in 0..200 {
            drop(s.write(WriteOp::Echoes(vec![echo(i), echo(i + 1000)])));
        }
        s.write(WriteOp::Barrier).await.unwrap().unwrap();
        assert_eq!(s.echoes(None).unwrap().len(), 400);
    }
}
