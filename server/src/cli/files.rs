//! Reading and writing the stable file formats, with errors that name the file.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};

use anyhow::{anyhow, bail, Context, Result};
use tofu_core::tracker::TrackRow;
use tofu_core::{CoreError, Event, Site};

/// Reads a text file.
pub fn read_text(path: &Path) -> Result<String> {
    let bytes = std::fs::read(path).with_context(|| format!("cannot read {}", path.display()))?;
    String::from_utf8(bytes).map_err(|e| {
        // Name where: a stray Latin-1 byte in one line of a large trace is otherwise hard
        // to find ("stream did not contain valid UTF-8").
        let good = &e.as_bytes()[..e.utf8_error().valid_up_to()];
        let line = 1 + good.iter().filter(|&&b| b == b'\n').count();
        let column = 1 + good.iter().rev().take_while(|&&b| b != b'\n').count();
        anyhow!(
            "cannot read {}: line {line}, byte {column} of the line is not UTF-8 text (the \
             files are UTF-8: is it in another encoding, or binary?)",
            path.display()
        )
    })
}

/// Reads and validates a site file.
pub fn read_site(path: &Path) -> Result<Site> {
    Ok(read_site_and_text(path)?.0)
}

/// Reads a site file and keeps its text (for the fields Tofu does not know, which a
/// rewrite of the file keeps): one read, so the two cannot come from different versions.
pub fn read_site_and_text(path: &Path) -> Result<(Site, String)> {
    let text = read_text(path)?;
    let site = Site::from_json(&text).with_context(|| format!("in {}", path.display()))?;
    Ok((site, text))
}

/// Reads a trace file (JSON Lines).
pub fn read_trace(path: &Path) -> Result<Vec<Event>> {
    tofu_core::trace::parse_trace(&read_text(path)?)
        .with_context(|| format!("in {}", path.display()))
}

/// Reads a track file (TRACK.csv); an error names the file and line.
pub fn read_track(path: &Path) -> Result<Vec<TrackRow>> {
    tofu_core::evaluate::parse_track_csv(&read_text(path)?).map_err(|e| match e {
        CoreError::TrackLine { line, message } => {
            anyhow!("{} line {line}: {message}", path.display())
        }
        e => anyhow::Error::new(e).context(format!("in {}", path.display())),
    })
}

/// Writes a file, creating its parent directory; see [`write_all`].
pub fn write_text(path: &Path, text: &str) -> Result<()> {
    write_all(&[(path, text)])
}

/// Writes several files all or nothing. A regular file (or a new one) is written whole to a
/// temporary sibling first and renamed over the path once every output is written, so a
/// failure never leaves half a file, nor one output of a command without the others; a
/// symbolic link is followed (the file it points at is replaced, the link kept); a FIFO, a
/// device (`/dev/null`) or an open file (`/dev/stdout`, also named `-`) is written straight
/// to; a directory
/// is refused before anything is written. Temporary files are removed on any error.
pub fn write_all(outputs: &[(&Path, &str)]) -> Result<()> {
    let plans = outputs
        .iter()
        .map(|&(path, text)| plan(path).map(|dest| (path, dest, text)))
        .collect::<Result<Vec<_>>>()?;
    refuse_shared(plans.iter().map(|(path, dest, _)| (*path, dest)))?;
    let mut staged = Staged(Vec::new());
    for &(path, ref dest, text) in &plans {
        if let Dest::Replace(target) = dest {
            staged.0.push((stage(path, target, text)?, target.clone()));
        }
    }
    for &(path, ref dest, text) in &plans {
        if let Dest::Direct(target) = dest {
            // Appended, not truncated: `--summary /dev/stdout >> run.log` keeps the log, and
            // two outputs to one open file follow each other.
            std::fs::OpenOptions::new()
                .append(true)
                .open(target)
                .and_then(|mut f| std::io::Write::write_all(&mut f, text.as_bytes()))
                .with_context(|| format!("cannot write {}", path.display()))?;
        }
    }
    staged.commit()
}

/// The kinds of file the commands write, told apart by their first line.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FileKind {
    /// A site file (one JSON object).
    Site,
    /// A trace (JSON Lines of events).
    Trace,
    /// A TRACK.csv.
    Track,
}

impl FileKind {
    fn name(self) -> &'static str {
        match self {
            FileKind::Site => "a site file",
            FileKind::Trace => "a trace",
            FileKind::Track => "a TRACK.csv",
        }
    }

    /// What an existing file's opening says it is, if one of these.
    fn of(head: &str) -> Option<FileKind> {
        let head = head.trim_start_matches('\u{feff}');
        let first = head.lines().next().unwrap_or("").trim();
        if first.starts_with("t,x,y") {
            return Some(FileKind::Track);
        }
        // A trace's first line is a whole event; a site's is an opening brace, or a
        // whole object that is no event.
        match serde_json::from_str::<serde_json::Value>(first) {
            Ok(v) if v.get("t").is_some() && v.get("type").is_some() => Some(FileKind::Trace),
            Ok(v) if v.is_object() => Some(FileKind::Site),
            _ if first == "{" || first.starts_with("{\"") && !first.ends_with('}') => {
                Some(FileKind::Site)
            }
            _ => None,
        }
    }
}

/// Refuses to replace an existing file of another kind than `writing`: every flag reads
/// `TOFU_<FLAG>`, and `TOFU_OUT` names replay's track, simulate's trace and calibrate's site
/// alike, so one exported for one command had another write over its file (a review saw a
/// TRACK.csv replaced by a site). A file of no known kind, or of this one, may be replaced.
pub fn refuse_other_kind(path: &Path, flag: &str, writing: FileKind) -> Result<()> {
    // Regular files only: reading `/dev/stdout` on a terminal would wait for a key.
    if !std::fs::metadata(path).is_ok_and(|m| m.is_file()) {
        return Ok(());
    }
    let Ok(mut f) = std::fs::File::open(path) else {
        return Ok(());
    };
    let mut buf = vec![0u8; 4096];
    let n = std::io::Read::read(&mut f, &mut buf).unwrap_or(0);
    let head = String::from_utf8_lossy(&buf[..n]);
    match FileKind::of(&head) {
        Some(k) if k != writing => bail!(
            "{flag} {} holds {}, and this command would replace it with {}: choose another \
             path (is {flag} set in the environment for another command?)",
            path.display(),
            k.name(),
            writing.name()
        ),
        _ => Ok(()),
    }
}

/// Refuses, before anything is read or written, outputs that would destroy an input
/// (`--out` naming the trace) or each other (`--out` and `--summary` naming one file).
/// Open files and devices (`/dev/stdout`, `/dev/null`) may be named more than once.
pub fn check_outputs(inputs: &[&Path], outputs: &[&Path]) -> Result<()> {
    let plans = outputs
        .iter()
        .map(|p| plan(p).map(|dest| (*p, dest)))
        .collect::<Result<Vec<_>>>()?;
    refuse_shared(plans.iter().map(|(p, dest)| (*p, dest)))?;
    for out in outputs {
        let Ok(o) = std::fs::metadata(out) else {
            continue;
        };
        for input in inputs {
            if o.is_file() && std::fs::metadata(input).is_ok_and(|i| same_file(&i, &o)) {
                bail!(
                    "cannot write {}: it is the input {}; choose another output path",
                    out.display(),
                    input.display()
                );
            }
        }
    }
    Ok(())
}

/// Refuses a recording given twice (by any name: a link, `./`, or a copy: files of the
/// same bytes), which a calibration would count twice (three copies of one walk gave a
/// gait "spread over 3 walks" of 0.5°, written into the site as the tracker's prior).
pub fn refuse_repeated_inputs(inputs: &[&Path]) -> Result<()> {
    let meta: Vec<_> = inputs.iter().map(|p| std::fs::metadata(p).ok()).collect();
    // A copy has the same length, then the same digest (each file read once at most).
    let mut digests: Vec<Option<[u8; 32]>> = vec![None; inputs.len()];
    let mut digest = |k: usize| -> Option<[u8; 32]> {
        if digests[k].is_none() {
            use sha2::Digest as _;
            let bytes = std::fs::read(inputs[k]).ok()?;
            digests[k] = Some(sha2::Sha256::digest(&bytes).into());
        }
        digests[k]
    };
    for i in 0..inputs.len() {
        let Some(a) = &meta[i] else { continue };
        for j in i + 1..inputs.len() {
            let Some(b) = &meta[j] else { continue };
            let (x, y) = (inputs[i].display(), inputs[j].display());
            if same_file(a, b) {
                bail!("{x} and {y} are the same recording: give each trace once");
            }
            if a.is_file()
                && b.is_file()
                && a.len() == b.len()
                && digest(i).is_some()
                && digest(i) == digest(j)
            {
                bail!("{x} and {y} hold the same bytes (a copy of one recording): give each trace once");
            }
        }
    }
    Ok(())
}

/// Refuses two planned outputs that resolve to the same regular file (or new file).
fn refuse_shared<'a>(planned: impl Iterator<Item = (&'a Path, &'a Dest)>) -> Result<()> {
    let targets: Vec<(&Path, PathBuf)> = planned
        .filter_map(|(path, dest)| match dest {
            Dest::Replace(t) => Some((path, identity(t))),
            Dest::Direct(_) => None,
        })
        .collect();
    for (i, (a, ta)) in targets.iter().enumerate() {
        if let Some((b, _)) = targets[i + 1..].iter().find(|(_, tb)| tb == ta) {
            bail!(
                "{} and {} name the same file: each output needs its own",
                a.display(),
                b.display()
            );
        }
    }
    Ok(())
}

/// The same file on disk (device and inode).
fn same_file(a: &std::fs::Metadata, b: &std::fs::Metadata) -> bool {
    use std::os::unix::fs::MetadataExt;
    a.dev() == b.dev() && a.ino() == b.ino()
}

/// An absolute name for a resolved output path that may not exist yet: the canonical path
/// of the file, else of its nearest existing ancestor joined with the rest.
fn identity(target: &Path) -> PathBuf {
    let abs = std::path::absolute(target).unwrap_or_else(|_| target.to_path_buf());
    for dir in abs.ancestors() {
        if let Ok(c) = std::fs::canonicalize(dir) {
            return match abs.strip_prefix(dir) {
                Ok(rest) if !rest.as_os_str().is_empty() => c.join(rest),
                _ => c,
            };
        }
    }
    abs
}

/// Where one output goes.
enum Dest {
    /// A regular file (or none yet) at this resolved path: written by rename.
    Replace(PathBuf),
    /// A FIFO, device, socket or open file (`/dev/stdout`): written in place.
    Direct(PathBuf),
}

/// Temporary files written but not yet renamed, with their destinations; dropping them
/// (on an error) removes the temporary files.
struct Staged(Vec<(PathBuf, PathBuf)>);

impl Staged {
    /// Renames every temporary file over its destination.
    fn commit(mut self) -> Result<()> {
        while !self.0.is_empty() {
            let (tmp, dest) = self.0.remove(0);
            if let Err(e) = std::fs::rename(&tmp, &dest) {
                let _ = std::fs::remove_file(&tmp);
                return Err(e).with_context(|| format!("cannot write {}", dest.display()));
            }
        }
        Ok(())
    }
}

impl Drop for Staged {
    fn drop(&mut self) {
        for (tmp, _) in &self.0 {
            let _ = std::fs::remove_file(tmp);
        }
    }
}

/// Most symbolic links followed from one path (Linux's MAXSYMLINKS).
const MAX_SYMLINKS: usize = 40;

/// Resolves `path` through symbolic links and decides how to write it, with no side effect;
/// refuses a directory, or a parent that exists and is not a directory.
fn plan(path: &Path) -> Result<Dest> {
    // `-`, the usual name of standard output (it wrote a file named `-`, a review found).
    if path == Path::new("-") {
        return Ok(Dest::Direct(PathBuf::from("/dev/stdout")));
    }
    let cannot = || format!("cannot write {}", path.display());
    let mut target = path.to_path_buf();
    for _ in 0..=MAX_SYMLINKS {
        let meta = match std::fs::symlink_metadata(&target) {
            Ok(m) => m,
            Err(e)
                if matches!(
                    e.kind(),
                    std::io::ErrorKind::NotFound | std::io::ErrorKind::NotADirectory
                ) =>
            {
                check_parent(path, &target)?;
                return Ok(Dest::Replace(target));
            }
            Err(e) => return Err(e).with_context(cannot),
        };
        let kind = meta.file_type();
        if kind.is_symlink() && names_an_open_file(&target) {
            return Ok(Dest::Direct(path.to_path_buf()));
        }
        if kind.is_symlink() {
            let link = std::fs::read_link(&target).with_context(cannot)?;
            target = match target.parent() {
                Some(dir) if link.is_relative() => dir.join(link),
                _ => link,
            };
        } else if kind.is_dir() {
            bail!("cannot write {}: it is a directory", path.display());
        } else if kind.is_file() {
            return Ok(Dest::Replace(target));
        } else {
            return Ok(Dest::Direct(target));
        }
    }
    bail!(
        "cannot write {}: more than {MAX_SYMLINKS} symbolic links",
        path.display()
    )
}

/// True for a link in `/proc` (`/dev/stdout` → `/proc/self/fd/1`): it names an open file
/// (a pipe, a terminal, the file the shell redirected to), which is written in place.
fn names_an_open_file(link: &Path) -> bool {
    link.parent()
        .and_then(|d| std::fs::canonicalize(d).ok())
        .is_some_and(|d| d.starts_with("/proc"))
}

/// Checks that the nearest existing ancestor of `target` (the resolved `path`) is a
/// directory, so its missing parents can be created.
fn check_parent(path: &Path, target: &Path) -> Result<()> {
    for dir in target.ancestors().skip(1) {
        if dir.as_os_str().is_empty() {
            return Ok(());
        }
        if let Ok(meta) = std::fs::metadata(dir) {
            if !meta.is_dir() {
                bail!(
                    "cannot write {}: {} is not a directory",
                    path.display(),
                    dir.display()
                );
            }
            return Ok(());
        }
    }
    Ok(())
}

/// Temporary files made by this process so far (with the pid, a name no other run shares).
static TMP_COUNT: AtomicU64 = AtomicU64::new(0);

/// Writes `text` to a new temporary sibling of `target` (creating its parent directory)
/// with the permissions of the file it will replace; removes it again on an error.
fn stage(path: &Path, target: &Path, text: &str) -> Result<PathBuf> {
    let dir = target.parent().filter(|d| !d.as_os_str().is_empty());
    if let Some(dir) = dir {
        std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    }
    let name = target
        .file_name()
        .with_context(|| format!("cannot write {}: the path names no file", path.display()))?;
    let mut tmp_name = name.to_os_string();
    tmp_name.push(format!(
        ".{}.{}.tmp~",
        std::process::id(),
        TMP_COUNT.fetch_add(1, Ordering::Relaxed)
    ));
    let tmp = dir.map_or_else(|| PathBuf::from(&tmp_name), |d| d.join(&tmp_name));
    let written = std::fs::write(&tmp, text).and_then(|()| match std::fs::metadata(target) {
        Ok(old) => std::fs::set_permissions(&tmp, old.permissions()),
        Err(_) => Ok(()),
    });
    if let Err(e) = written {
        let _ = std::fs::remove_file(&tmp);
        // Named by the path asked for: the temporary name (`k.csv.123.0.tmp~`) means nothing
        // to the user, and the directory is what must be writable.
        let dir = dir.unwrap_or(Path::new("."));
        return Err(e).with_context(|| {
            format!(
                "cannot write {} (it is written to a new file in {} and renamed)",
                path.display(),
                dir.display()
            )
        });
    }
    Ok(tmp)
}

/// `target` (absolute) as a path relative to the directory of the file `file` (which may
/// not exist yet); `target` itself when they share no root.
pub fn relative_to_file(target: &Path, file: &Path) -> PathBuf {
    let dir = file
        .parent()
        .filter(|d| !d.as_os_str().is_empty())
        .unwrap_or(Path::new("."));
    let Ok(dir) = std::path::absolute(dir) else {
        return target.to_path_buf();
    };
    // Resolve symlinks where the directory exists (the target is canonical already).
    let dir = dir.canonicalize().unwrap_or(dir);
    let t: Vec<_> = target.components().collect();
    let d: Vec<_> = dir.components().collect();
    let common = t.iter().zip(&d).take_while(|(a, b)| a == b).count();
    if common == 0 {
        return target.to_path_buf();
    }
    let mut rel = PathBuf::new();
    for _ in common..d.len() {
        rel.push("..");
    }
    for c in &t[common..] {
        rel.push(c);
    }
    rel
}

/// A site's floor plan named as seen from `out`, when the site read from `given` is written
/// to another directory: DESIGN.md names the image relative to the site file, so a copy
/// elsewhere (`calibrate --out cal/site.json`) must name it anew. Absolute paths and URLs
/// are left as they are.
pub fn rebase_floorplan(site: &mut tofu_core::Site, given: &Path, out: &Path) {
    let Some(fp) = site.floorplan.as_mut() else {
        return;
    };
    let image = Path::new(&fp.image);
    if image.is_absolute() || fp.image.contains("://") || out == Path::new("-") {
        return;
    }
    let dir_of = |p: &Path| {
        let d = p.parent().filter(|d| !d.as_os_str().is_empty());
        std::path::absolute(d.unwrap_or(Path::new(".")))
    };
    let (Ok(from), Ok(to)) = (dir_of(given), dir_of(out)) else {
        return;
    };
    let canonical = |d: PathBuf| d.canonicalize().unwrap_or(d);
    if canonical(from.clone()) == canonical(to) {
        return;
    }
    let target = canonical(from.join(image));
    fp.image = relative_to_file(&target, out)
        .to_string_lossy()
        .into_owned();
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The names in `dir`, sorted.
    fn names(dir: &Path) -> Vec<String> {
        let mut v: Vec<String> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        v.sort();
        v
    }

    #[test]
    fn replaces_a_regular_file_and_creates_parents() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("a/b/x.csv");
        write_text(&p, "one").unwrap();
        write_text(&p, "two").unwrap();
        assert_eq!(std::fs::read_to_string(&p).unwrap(), "two");
        assert_eq!(names(&d.path().join("a/b")), ["x.csv"]);
    }

    #[test]
    fn a_directory_is_refused_and_leaves_nothing() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("adir");
        std::fs::create_dir(&p).unwrap();
        let e = format!("{:#}", write_text(&p, "x").unwrap_err());
        assert!(e.contains("is a directory"), "{e}");
        assert_eq!(names(d.path()), ["adir"]);
        assert!(names(&p).is_empty());
    }

    #[test]
    fn a_symlink_is_followed_and_kept() {
        let d = tempfile::tempdir().unwrap();
        let target = d.path().join("real.csv");
        std::fs::write(&target, "old").unwrap();
        let link = d.path().join("link.csv");
        std::os::unix::fs::symlink("real.csv", &link).unwrap();
        write_text(&link, "new").unwrap();
        assert!(std::fs::symlink_metadata(&link)
            .unwrap()
            .file_type()
            .is_symlink());
        assert_eq!(std::fs::read_to_string(&target).unwrap(), "new");
        assert_eq!(names(d.path()), ["link.csv", "real.csv"]);
    }

    #[test]
    fn a_fifo_is_written_in_place() {
        use std::os::unix::fs::FileTypeExt;
        let d = tempfile::tempdir().unwrap();
        let fifo = d.path().join("f");
        let ok = std::process::Command::new("mkfifo")
            .arg(&fifo)
            .status()
            .unwrap();
        assert!(ok.success());
        let reader = {
            let fifo = fifo.clone();
            std::thread::spawn(move || std::fs::read_to_string(fifo).unwrap())
        };
        write_text(&fifo, "through the pipe").unwrap();
        assert!(std::fs::symlink_metadata(&fifo)
            .unwrap()
            .file_type()
            .is_fifo());
        assert_eq!(reader.join().unwrap(), "through the pipe");
        assert_eq!(names(d.path()), ["f"]);
    }

    #[test]
    fn an_open_file_in_proc_is_written_in_place() {
        use std::os::fd::AsRawFd;
        let d = tempfile::tempdir().unwrap();
        let real = d.path().join("out.txt");
        let open = std::fs::File::create(&real).unwrap();
        // What `/dev/stdout` resolves to when the shell redirects to out.txt.
        let fd = PathBuf::from(format!("/proc/self/fd/{}", open.as_raw_fd()));
        write_text(&fd, "in place").unwrap();
        assert_eq!(std::fs::read_to_string(&real).unwrap(), "in place");
        assert_eq!(names(d.path()), ["out.txt"]);
    }

    #[test]
    fn outputs_are_all_or_nothing_and_temp_names_differ() {
        let d = tempfile::tempdir().unwrap();
        let blocker = d.path().join("afile");
        std::fs::write(&blocker, "").unwrap();
        let good = d.path().join("x.csv");
        let bad = blocker.join("x.json");
        let e = format!(
            "{:#}",
            write_all(&[(&good, "csv"), (&bad, "json")]).unwrap_err()
        );
        assert!(e.contains("is not a directory"), "{e}");
        assert_eq!(names(d.path()), ["afile"]);
        // x.csv and x.json used to share the temporary name x.tmp~.
        let json = d.path().join("x.json");
        let a = stage(&good, &good, "a").unwrap();
        let b = stage(&json, &json, "b").unwrap();
        assert_ne!(a, b);
    }
}

#[cfg(test)]
mod kind_tests {
    use super::FileKind;

    #[test]
    fn file_kinds_are_told_by_their_first_line() {
        assert_eq!(FileKind::of("t,x,y,cov_xx\n1,2"), Some(FileKind::Track));
        assert_eq!(FileKind::of("\u{feff}t,x,y\n"), Some(FileKind::Track));
        assert_eq!(
            FileKind::of("{\"t\":0.0,\"type\":\"accel\",\"x\":0,\"y\":0,\"z\":9.8}\n{\"t\":0.01"),
            Some(FileKind::Trace)
        );
        assert_eq!(FileKind::of("{\n  \"anchors\": ["), Some(FileKind::Site));
        assert_eq!(
            FileKind::of("{\"anchors\": [], \"name\": \"x\"}"),
            Some(FileKind::Site)
        );
        assert_eq!(
            FileKind::of("{\"name\": \"x\",\n\"anchors\": []}"),
            Some(FileKind::Site)
        );
        assert_eq!(FileKind::of("hello"), None);
        assert_eq!(FileKind::of(""), None);
    }
}
