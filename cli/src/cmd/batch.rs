//! `meshpad batch`: a JSONL manifest of edit sequences applied through an orchestrator, one
//! shard of it per process (a Kubernetes Indexed Job runs one process per shard).
//!
//! Each line is a sequence manifest (the format of `meshpad sequence`) with an `"id"`; paths
//! are relative to the JSONL file. A sequence's results appear as `OUT/<id>/` only when every
//! step is written (the directory is filled under `OUT/.partial/` and renamed into place), so
//! a process killed at any point leaves no half sequence behind, and a restart skips what is
//! done and redoes only what was in flight.
//!
//! Exit codes: 0 when every sequence of the shard is done; 3 when some could not be done for
//! a reason a retry may cure (the server unavailable, overloaded or past the deadline); 2 when
//! the rest were bad input (a malformed manifest, a missing file, INVALID_ARGUMENT), which no
//! retry cures; 1 for anything else.

use std::collections::HashSet;
use std::io::IsTerminal as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::{Duration, Instant};

use anyhow::{bail, Context as _};
use meshpad_api::pb::orchestrator_client::OrchestratorClient;
use meshpad_api::{convert, pb};
use meshpad_pipeline::manifest::Manifest;

use super::common;
use super::remote::{exit_code, server_error};
use super::sequence::{remote_steps, StepWriter};

/// Arguments of `meshpad batch`.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// The manifest: one JSON sequence manifest with an "id" per line (blank lines and lines
    /// starting with '#' are skipped).
    pub manifest: PathBuf,
    /// The orchestrator (http://HOST:PORT or https://...).
    #[arg(long, env = "MESHPAD_SERVER")]
    pub server: String,
    /// With an https:// server: the CA certificate (PEM) to verify it against.
    #[arg(long, env = "MESHPAD_TLS_CA")]
    pub tls_ca: Option<PathBuf>,
    #[command(flatten)]
    pub auth: meshpad_server::client::ClientAuthArgs,
    /// Output directory: OUT/<id>/ per sequence, OUT/batch-<I>-of-<N>.json per shard.
    #[arg(long, env = "MESHPAD_BATCH_OUT")]
    pub out: PathBuf,
    /// This process's shard, I/N: it takes the sequences whose position modulo N is I.
    /// Default: JOB_COMPLETION_INDEX (set by an Indexed Job) of --shards.
    #[arg(long, env = "MESHPAD_SHARD")]
    pub shard: Option<Shard>,
    /// Number of shards when --shard is not given.
    #[arg(long, env = "MESHPAD_SHARDS", default_value_t = 1)]
    pub shards: u32,
    /// Sequences in flight at once.
    #[arg(long, env = "MESHPAD_BATCH_CONCURRENCY", default_value_t = 4)]
    pub concurrency: usize,
    /// Tries per sequence when the server is unavailable or overloaded (backoff doubles
    /// from 0.5 s).
    #[arg(long, env = "MESHPAD_BATCH_TRIES", default_value_t = 4)]
    pub tries: u32,
    /// Deadline of one sequence, seconds.
    #[arg(long, env = "MESHPAD_BATCH_TIMEOUT_SECS", default_value_t = 600)]
    pub timeout_secs: u64,
    /// Mesh format of the steps' files (glb, gltf, obj, ply or stl).
    #[arg(long, default_value = "glb")]
    pub format: String,
}

/// A shard `I/N`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Shard {
    index: u32,
    count: u32,
}

impl std::str::FromStr for Shard {
    type Err = String;

    fn from_str(s: &str) -> Result<Shard, String> {
        let (i, n) = s
            .split_once('/')
            .ok_or_else(|| format!("shard {s:?} is not I/N"))?;
        let parse = |v: &str| {
            v.trim()
                .parse::<u32>()
                .map_err(|_| format!("shard {s:?} is not I/N"))
        };
        Shard::new(parse(i)?, parse(n)?)
    }
}

impl Shard {
    fn new(index: u32, count: u32) -> Result<Shard, String> {
        if count == 0 || index >= count {
            return Err(format!(
                "shard {index}/{count}: the index must be below the count"
            ));
        }
        Ok(Shard { index, count })
    }

    fn resolve(args: &Args) -> anyhow::Result<Shard> {
        if let Some(s) = args.shard {
            return Ok(s);
        }
        let index = match std::env::var("JOB_COMPLETION_INDEX") {
            Ok(v) => v
                .trim()
                .parse()
                .with_context(|| format!("JOB_COMPLETION_INDEX {v:?} is not a number"))?,
            Err(_) => 0,
        };
        Shard::new(index, args.shards).map_err(anyhow::Error::msg)
    }

    /// `I`.
    pub fn index(&self) -> u32 {
        self.index
    }

    /// `N`.
    pub fn count(&self) -> u32 {
        self.count
    }

    fn takes(&self, position: usize) -> bool {
        position % self.count as usize == self.index as usize
    }
}

/// One sequence of the manifest.
#[derive(Debug)]
struct Entry {
    id: String,
    line: usize,
    manifest: Manifest,
}

/// Ids name directories, so they are kept to a portable, unsurprising alphabet.
fn check_id(id: &str) -> Result<(), String> {
    let ok = !id.is_empty()
        && id.len() <= 128
        && !id.starts_with('.')
        && id
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'));
    if ok {
        Ok(())
    } else {
        Err(format!(
            "id {id:?} must be 1 to 128 of A-Z a-z 0-9 - _ . and not start with '.'"
        ))
    }
}

/// Every line checked before any work starts: a broken manifest fails every shard the same.
fn parse(text: &str) -> anyhow::Result<Vec<Entry>> {
    let mut out = Vec::new();
    let mut seen = HashSet::new();
    for (i, raw) in text.lines().enumerate() {
        let line = i + 1;
        let raw = raw.trim();
        if raw.is_empty() || raw.starts_with('#') {
            continue;
        }
        let mut v: serde_json::Value =
            serde_json::from_str(raw).with_context(|| format!("manifest line {line}"))?;
        let id = match v.as_object_mut().and_then(|o| o.remove("id")) {
            Some(serde_json::Value::String(s)) => s,
            Some(_) => bail!("manifest line {line}: \"id\" must be a string"),
            None => bail!("manifest line {line}: no \"id\""),
        };
        check_id(&id).map_err(|e| anyhow::anyhow!("manifest line {line}: {e}"))?;
        if !seen.insert(id.clone()) {
            bail!("manifest line {line}: id {id:?} appears twice");
        }
        let manifest = Manifest::parse(&v.to_string())
            .with_context(|| format!("manifest line {line} ({id})"))?;
        out.push(Entry { id, line, manifest });
    }
    Ok(out)
}

/// How one sequence ended.
#[derive(Debug)]
enum Outcome {
    Done,
    Skipped,
    Failed { code: u8, message: String },
}

/// Runs the subcommand.
pub fn run(args: Args) -> anyhow::Result<()> {
    common::check_mesh_output(&PathBuf::from(format!("x.{}", args.format)), false)?;
    if args.concurrency == 0 || args.tries == 0 {
        bail!("--concurrency and --tries must be at least 1");
    }
    let shard = Shard::resolve(&args)?;
    let text = std::fs::read_to_string(&args.manifest)
        .with_context(|| format!("reading {}", args.manifest.display()))?;
    let entries: Vec<Entry> = parse(&text)?
        .into_iter()
        .enumerate()
        .filter(|(k, _)| shard.takes(*k))
        .map(|(_, e)| e)
        .collect();
    let partial = args.out.join(".partial");
    std::fs::create_dir_all(&partial).with_context(|| format!("creating {}", partial.display()))?;

    // Every sequence runs as batch work: interactive callers go first.
    let remote = super::remote::Remote::connect(
        &args.server,
        args.tls_ca.as_deref(),
        &args.auth,
        meshpad_server::Priority::Batch,
    )?;
    let base = args
        .manifest
        .parent()
        .filter(|p| !p.as_os_str().is_empty())
        .unwrap_or(Path::new("."))
        .to_owned();
    let started = Instant::now();
    let progress = Progress::new(entries.len() as u64);
    let job = Arc::new(Job {
        channel: remote.channel(),
        base,
        out: args.out.clone(),
        format: args.format.clone(),
        tries: args.tries,
        timeout: Duration::from_secs(args.timeout_secs),
        progress,
    });
    let outcomes = remote.block_on(async {
        let gate = Arc::new(tokio::sync::Semaphore::new(args.concurrency));
        let mut tasks = tokio::task::JoinSet::new();
        for (k, entry) in entries.into_iter().enumerate() {
            let job = job.clone();
            let permit = gate.clone().acquire_owned().await?;
            tasks.spawn(async move {
                let outcome = job.sequence(&entry).await;
                job.progress.finished(&entry.id, &outcome);
                drop(permit);
                (k, entry.id, entry.line, outcome)
            });
        }
        let mut outcomes = Vec::new();
        while let Some(r) = tasks.join_next().await {
            outcomes.push(r?);
        }
        outcomes.sort_by_key(|(k, ..)| *k);
        anyhow::Ok(outcomes)
    })?;
    job.progress.clear();

    let count = |f: fn(&Outcome) -> bool| outcomes.iter().filter(|(_, _, _, o)| f(o)).count();
    let done = count(|o| matches!(o, Outcome::Done));
    let skipped = count(|o| matches!(o, Outcome::Skipped));
    let failed: Vec<serde_json::Value> = outcomes
        .iter()
        .filter_map(|(_, id, line, o)| match o {
            Outcome::Failed { code, message } => Some(serde_json::json!({
                "id": id, "line": line, "exit_code": code, "error": message,
            })),
            _ => None,
        })
        .collect();
    let summary = serde_json::json!({
        "shard": shard.index,
        "shards": shard.count,
        "sequences": outcomes.len(),
        "done": done,
        "skipped": skipped,
        "failed": failed,
        "elapsed_s": started.elapsed().as_secs_f64(),
    });
    common::write_atomic(
        &args
            .out
            .join(format!("batch-{}-of-{}.json", shard.index, shard.count)),
        serde_json::to_string_pretty(&summary)?.as_bytes(),
    )?;
    println!(
        "shard {}/{}: {} sequences, {done} done, {skipped} already done, {} failed, {:.1} s",
        shard.index,
        shard.count,
        outcomes.len(),
        failed.len(),
        started.elapsed().as_secs_f64()
    );
    let codes: Vec<u8> = outcomes
        .iter()
        .filter_map(|(_, _, _, o)| match o {
            Outcome::Failed { code, .. } => Some(*code),
            _ => None,
        })
        .collect();
    // A retry of the shard makes progress only if something failed for a passing reason.
    let code = [3, 1, 2].into_iter().find(|c| codes.contains(c));
    match code {
        None => Ok(()),
        Some(code) => Err(anyhow::Error::new(Failed {
            code,
            failed: codes.len(),
        })),
    }
}

/// The shard ended with failed sequences; `code` is the exit code.
#[derive(Debug)]
pub struct Failed {
    /// The exit code (see the module's doc).
    pub code: u8,
    failed: usize,
}

impl std::fmt::Display for Failed {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{} sequences failed (see the shard's summary)",
            self.failed
        )
    }
}

impl std::error::Error for Failed {}

/// What every sequence task shares.
#[derive(Debug)]
struct Job {
    channel: meshpad_server::client::AuthChannel,
    base: PathBuf,
    out: PathBuf,
    format: String,
    tries: u32,
    timeout: Duration,
    progress: Progress,
}

impl Job {
    async fn sequence(&self, entry: &Entry) -> Outcome {
        let done = self.out.join(&entry.id);
        if done.is_dir() {
            return Outcome::Skipped;
        }
        let fail = |e: anyhow::Error| Outcome::Failed {
            code: exit_code(&e),
            message: format!("{e:#}").replace('\n', " "),
        };
        let steps = match remote_steps(&entry.manifest, &self.base) {
            Ok(s) => s,
            Err(e) => return fail(e),
        };
        let mut backoff = Duration::from_millis(500);
        let mut attempt = 1;
        loop {
            let r = self.attempt(entry, steps.clone()).await;
            match r {
                Ok(()) => return Outcome::Done,
                Err(e) if attempt_code(&e) == 3 && attempt < self.tries => {
                    self.progress
                        .note(&format!("{}: {e:#}; retrying in {backoff:?}", entry.id));
                    tokio::time::sleep(backoff).await;
                    backoff *= 2;
                    attempt += 1;
                }
                Err(e) => {
                    return Outcome::Failed {
                        code: attempt_code(&e),
                        message: format!("{:#}", e.context(format!("sequence {}", entry.id)))
                            .replace('\n', " "),
                    }
                }
            }
        }
    }

    /// One try: results into a fresh partial directory, renamed into place when complete.
    async fn attempt(&self, entry: &Entry, steps: Vec<pb::SequenceStep>) -> anyhow::Result<()> {
        let partial = self.out.join(".partial").join(&entry.id);
        remove_dir(&partial)?;
        std::fs::create_dir_all(&partial)
            .with_context(|| format!("creating {}", partial.display()))?;
        let expected = steps.len();
        let mut writer = StepWriter::new(&partial, &self.format, true);
        let mut request = tonic::Request::new(tokio_stream::iter(steps));
        request.set_timeout(self.timeout);
        let mut client = OrchestratorClient::new(self.channel.clone())
            .max_decoding_message_size(64 << 20)
            .max_encoding_message_size(64 << 20);
        let mut stream = client
            .apply_sequence(request)
            .await
            .map_err(server_error)?
            .into_inner();
        let mut got = 0;
        while let Some(r) = stream.message().await.map_err(server_error)? {
            let out = convert::edit_outcome(r.result.unwrap_or_default())?;
            writer.step(r.index as usize, &out);
            got += 1;
        }
        if got != expected {
            bail!("the server sent {got} of {expected} steps' results");
        }
        writer.finish()?;
        let done = self.out.join(&entry.id);
        match std::fs::rename(&partial, &done) {
            Ok(()) => Ok(()),
            // Another process finished the same sequence first; its copy is as good.
            Err(_) if done.is_dir() => remove_dir(&partial),
            Err(e) => Err(e).with_context(|| format!("moving results to {}", done.display())),
        }
    }
}

/// The server's errors by their status; the rest of a try's errors are this process's
/// (writing the results) or a reply it could not read, neither of them the input's fault.
fn attempt_code(e: &anyhow::Error) -> u8 {
    if e.chain().any(|c| c.is::<super::remote::ServerError>()) {
        exit_code(e)
    } else {
        1
    }
}

fn remove_dir(p: &Path) -> anyhow::Result<()> {
    match std::fs::remove_dir_all(p) {
        Ok(()) => Ok(()),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(()),
        Err(e) => Err(e).with_context(|| format!("removing {}", p.display())),
    }
}

/// A progress bar on a terminal; a line per finished sequence elsewhere (a pod's log).
#[derive(Debug)]
struct Progress {
    bar: Option<indicatif::ProgressBar>,
}

impl Progress {
    fn new(total: u64) -> Progress {
        let bar = std::io::stderr().is_terminal().then(|| {
            let bar = indicatif::ProgressBar::new(total);
            bar.set_style(
                indicatif::ProgressStyle::with_template(
                    "{bar:40} {pos}/{len} sequences, {elapsed} elapsed, eta {eta} {msg}",
                )
                .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
            );
            bar
        });
        Progress { bar }
    }

    fn note(&self, line: &str) {
        match &self.bar {
            Some(bar) => bar.println(line),
            None => eprintln!("{line}"),
        }
    }

    fn finished(&self, id: &str, outcome: &Outcome) {
        let line = match outcome {
            Outcome::Done => format!("done {id}"),
            Outcome::Skipped => format!("already done {id}"),
            Outcome::Failed { message, .. } => format!("failed {id}: {message}"),
        };
        match &self.bar {
            Some(bar) => {
                if !matches!(outcome, Outcome::Done | Outcome::Skipped) {
                    bar.println(&line);
                }
                bar.inc(1);
            }
            None => eprintln!("{line}"),
        }
    }

    fn clear(&self) {
        if let Some(bar) = &self.bar {
            bar.finish_and_clear();
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shards_split_positions_and_reject_bad_forms() {
        let s: Shard = "1/3".parse().unwrap();
        let taken: Vec<usize> = (0..7).filter(|k| s.takes(*k)).collect();
        assert_eq!(taken, vec![1, 4]);
        for bad in ["3/3", "0/0", "1", "a/2", "-1/2"] {
            assert!(bad.parse::<Shard>().is_err(), "{bad}");
        }
    }

    #[test]
    fn a_manifest_with_a_bad_line_is_refused_naming_the_line() {
        let good =
            r#"{"id": "a", "view": "front", "steps": [{"op": "generate", "sketch": "s.png"}]}"#;
        assert_eq!(parse(&format!("{good}\n\n# note\n")).unwrap().len(), 1);
        let cases = [
            (format!("{good}\n{good}"), "appears twice"),
            ("{\"steps\": []}".to_owned(), "no \"id\""),
            ("{\"id\": \"../x\", \"steps\": []}".to_owned(), "must be"),
            ("{\"id\": 3, \"steps\": []}".to_owned(), "must be a string"),
            (format!("{good}\nnot json"), "line 2"),
            (
                "{\"id\": \"b\", \"steps\": [], \"extra\": 1}".to_owned(),
                "line 1",
            ),
        ];
        for (text, want) in cases {
            let e = format!("{:#}", parse(&text).unwrap_err());
            assert!(e.contains(want), "{e} lacks {want}");
        }
    }
}
