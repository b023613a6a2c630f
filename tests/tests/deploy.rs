//! The deployment in `deploy/`, checked offline against the binaries it runs.
//!
//! Every kustomization under `deploy/k8s` is rendered with `kubectl kustomize` and validated
//! against the Kubernetes OpenAPI schemas (`kubernetes-validate --strict`, schemas bundled, no
//! cluster). The rendered objects are then held to the real programs: every flag and
//! `MESHPAD_*` variable a container sets exists in that binary's `--help`; every containerPort,
//! probe, Service targetPort, NetworkPolicy port and scrape annotation is the port that the
//! container's `--listen` / `--metrics-listen` really binds; the orchestrator's `--addition` /
//! `--deletion` URLs name the headless Services of pods running those binaries; the HPAs scale
//! on gauges the services export and the prometheus-adapter rules serve; the batch Job's
//! arguments are accepted by `meshpad batch`. The Dockerfiles are read statically: sources that
//! exist, binaries that are real `[[bin]]`s, flags that exist, a non-root numeric USER, and an
//! ignore file that keeps `target/` out of the context.
//!
//! Needs `kubectl` (kustomize v5; `deploy/install-kubectl.sh`) and the packages of
//! `deploy/requirements-test.txt`; both are installed by `.ci/run`. The binaries are the ones
//! `cargo test --workspace` builds beside this test.

use std::collections::{BTreeMap, BTreeSet, HashMap};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::{Arc, Mutex, OnceLock};

use anyhow::{bail, ensure, Context as _, Result};
use meshpad_e2e::{binary, repo};
use serde_json::Value;

/// Kubernetes versions the manifests must validate against: the kubectl the test renders with
/// (the Job's podFailurePolicy and backoffLimitPerIndex are served on by default from 1.31) and
/// the newest the validator knows.
const KUBERNETES_VERSIONS: &[&str] = &["1.32.0", "1.37.0"];

/// The model each model service loads from `--models`.
const MODEL_OF: &[(&str, &str)] = &[
    ("meshpad-addition", "addition"),
    ("meshpad-deletion", "deletion"),
];

/// The queue-depth gauge each model service's HorizontalPodAutoscaler scales on.
const HPA_METRIC_OF: &[(&str, &str)] = &[
    ("meshpad-addition", "meshpad_queue_size"),
    ("meshpad-deletion", "meshpad_admission_waiting"),
];

const ORCHESTRATOR: &str = "meshpad-orchestrator";
const NAMESPACE: &str = "meshpad";

// ---------------------------------------------------------------------------------------------
// problems

/// Everything wrong, collected, so one run names every mistake.
#[derive(Default)]
struct Problems(Vec<String>);

impl Problems {
    fn add(&mut self, what: impl Into<String>) {
        self.0.push(what.into());
    }

    fn check(&mut self, ok: bool, what: impl FnOnce() -> String) {
        if !ok {
            self.0.push(what());
        }
    }

    fn finish(self, what: &str) {
        assert!(
            self.0.is_empty(),
            "{what}: {} problem(s)\n  - {}",
            self.0.len(),
            self.0.join("\n  - ")
        );
    }
}

// ---------------------------------------------------------------------------------------------
// tools

fn deploy() -> PathBuf {
    repo().join("deploy")
}

fn tmp(name: &str) -> PathBuf {
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("deploy");
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn kubectl() -> Result<PathBuf> {
    static KUBECTL: OnceLock<Result<PathBuf, String>> = OnceLock::new();
    KUBECTL
        .get_or_init(|| {
            let exe = std::env::var_os("KUBECTL").unwrap_or_else(|| "kubectl".into());
            let out = Command::new(&exe)
                .args(["version", "--client"])
                .output()
                .map_err(|e| {
                    format!(
                        "kubectl not found ({e}): the deploy test renders the manifests with \
                         `kubectl kustomize`; install one with `bash deploy/install-kubectl.sh` \
                         (or set KUBECTL to its path)"
                    )
                })?;
            let text = String::from_utf8_lossy(&out.stdout).into_owned();
            let major = text
                .lines()
                .find_map(|l| l.strip_prefix("Kustomize Version: v"))
                .and_then(|v| v.split('.').next()?.parse::<u32>().ok());
            match major {
                Some(m) if m >= 5 => Ok(PathBuf::from(exe)),
                _ => Err(format!(
                    "{} has no kustomize v5 or newer (`kubectl version --client` said {:?}); \
                     install a newer one with `KUBECTL_INSTALL_FORCE=1 bash deploy/install-kubectl.sh`",
                    Path::new(&exe).display(),
                    text.trim()
                )),
            }
        })
        .clone()
        .map_err(anyhow::Error::msg)
}

/// `kubectl kustomize DIR` as a list of objects (YAML read by PyYAML, the validator's own
/// parser, and handed over as JSON).
fn render(dir: &str) -> Result<Arc<Vec<Value>>> {
    type Cache = Mutex<HashMap<String, Arc<Vec<Value>>>>;
    static RENDERS: OnceLock<Cache> = OnceLock::new();
    let cache = RENDERS.get_or_init(Default::default);
    if let Some(r) = cache.lock().unwrap().get(dir) {
        return Ok(Arc::clone(r));
    }
    let out = Command::new(kubectl()?)
        .arg("kustomize")
        .arg(deploy().join("k8s").join(dir))
        .output()
        .context("running kubectl kustomize")?;
    ensure!(
        out.status.success(),
        "kubectl kustomize deploy/k8s/{dir} failed:\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let file = tmp(&format!("{}.yaml", dir.replace('/', "-")));
    std::fs::write(&file, &out.stdout)?;
    let docs = yaml_to_json(&out.stdout)?;
    let docs = match docs {
        Value::Array(a) => a.into_iter().filter(|d| !d.is_null()).collect(),
        _ => bail!("kustomize output is not a list of documents"),
    };
    let docs = Arc::new(docs);
    cache
        .lock()
        .unwrap()
        .insert(dir.to_owned(), Arc::clone(&docs));
    Ok(docs)
}

/// Every YAML document of `yaml`, as a JSON array.
fn yaml_to_json(yaml: &[u8]) -> Result<Value> {
    use std::io::Write as _;
    let mut child = Command::new("python3")
        .args([
            "-c",
            "import json, sys, yaml; json.dump(list(yaml.safe_load_all(sys.stdin)), sys.stdout)",
        ])
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .context("python3 not found (needed to read YAML)")?;
    child.stdin.take().unwrap().write_all(yaml)?;
    let out = child.wait_with_output()?;
    ensure!(
        out.status.success(),
        "python3 could not read the YAML (PyYAML comes with \
         `pip install -r deploy/requirements-test.txt`):\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    Ok(serde_json::from_slice(&out.stdout)?)
}

/// Directories under deploy/k8s holding a kustomization, relative to it.
fn kustomizations() -> Vec<String> {
    fn walk(dir: &Path, root: &Path, out: &mut Vec<String>) {
        if dir.join("kustomization.yaml").is_file() {
            let rel = dir
                .strip_prefix(root)
                .unwrap()
                .to_string_lossy()
                .into_owned();
            out.push(rel);
        }
        let mut entries: Vec<_> = std::fs::read_dir(dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.is_dir())
            .collect();
        entries.sort();
        for e in entries {
            walk(&e, root, out);
        }
    }
    let root = deploy().join("k8s");
    let mut out = Vec::new();
    walk(&root, &root, &mut out);
    out
}

/// The overlays that deploy the services.
fn overlays() -> Vec<String> {
    kustomizations()
        .into_iter()
        .filter(|k| k.starts_with("overlays/"))
        .collect()
}

// ---------------------------------------------------------------------------------------------
// the binaries' --help

/// What a binary's `--help` says it takes.
#[derive(Debug, Default)]
struct Help {
    /// Long and short options: `--listen`, `-h`.
    flags: BTreeSet<String>,
    /// Options that take a value (`--listen <LISTEN>`).
    valued: BTreeSet<String>,
    /// Environment variable -> the option it sets.
    env: BTreeMap<String, String>,
    /// Option -> its default.
    defaults: BTreeMap<String, String>,
    /// Subcommands (from a `Commands:` section).
    commands: Vec<String>,
}

impl Help {
    fn parse(text: &str) -> Help {
        let mut h = Help::default();
        let mut current: Option<String> = None;
        let mut in_commands = false;
        for line in text.lines() {
            let t = line.trim_start();
            if !line.starts_with(' ') {
                in_commands = line.trim_end() == "Commands:";
            }
            if in_commands && line.starts_with("  ") && !t.is_empty() {
                let name = t.split_whitespace().next().unwrap_or_default();
                if name != "help" {
                    h.commands.push(name.to_owned());
                }
                continue;
            }
            let header = t.starts_with("--")
                || (t.starts_with('-') && t[1..].starts_with(|c: char| c.is_ascii_alphanumeric()));
            if header {
                // The option's header: up to the description (two spaces), if on the same line.
                let head = t.split("  ").next().unwrap_or(t);
                let mut long = None;
                for tok in head.split([' ', ',']).filter(|s| s.starts_with('-')) {
                    let name: String = tok
                        .chars()
                        .take_while(|c| c.is_ascii_alphanumeric() || *c == '-')
                        .collect();
                    if name.len() > 1 {
                        if name.starts_with("--") {
                            long = Some(name.clone());
                        }
                        if head.contains('<') {
                            h.valued.insert(name.clone());
                        }
                        h.flags.insert(name);
                    }
                }
                current = long;
            }
            if let Some(flag) = &current {
                if let Some(env) = bracket(line, "[env: ") {
                    let name = env.split('=').next().unwrap_or_default().to_owned();
                    h.env.insert(name, flag.clone());
                }
                if let Some(d) = bracket(line, "[default: ") {
                    h.defaults.insert(flag.clone(), d.to_owned());
                }
            }
        }
        h
    }
}

/// The text between `open` and the next `]` on `line`.
fn bracket<'a>(line: &'a str, open: &str) -> Option<&'a str> {
    let i = line.find(open)? + open.len();
    let j = line[i..].find(']')? + i;
    Some(&line[i..j])
}

/// `BIN [SUB] --help`, parsed.
fn help(bin: &str, sub: Option<&str>) -> Result<Arc<Help>> {
    type Cache = Mutex<HashMap<(String, Option<String>), Arc<Help>>>;
    static HELPS: OnceLock<Cache> = OnceLock::new();
    let cache = HELPS.get_or_init(Default::default);
    let key = (bin.to_owned(), sub.map(str::to_owned));
    if let Some(h) = cache.lock().unwrap().get(&key) {
        return Ok(Arc::clone(h));
    }
    let mut cmd = Command::new(binary(bin)?);
    cmd.args(sub).arg("--help");
    let out = cmd.output()?;
    ensure!(
        out.status.success(),
        "`{bin}{} --help` failed (is it a real {}?): {}",
        sub.map(|s| format!(" {s}")).unwrap_or_default(),
        if sub.is_some() {
            "subcommand"
        } else {
            "binary"
        },
        String::from_utf8_lossy(&out.stderr).trim()
    );
    let h = Arc::new(Help::parse(&String::from_utf8_lossy(&out.stdout)));
    cache.lock().unwrap().insert(key, Arc::clone(&h));
    Ok(h)
}

/// Every `MESHPAD_*`-style variable any subcommand of `bin` (or `bin` itself) reads.
fn all_env(bin: &str) -> Result<BTreeSet<String>> {
    let top = help(bin, None)?;
    let mut env: BTreeSet<String> = top.env.keys().cloned().collect();
    for c in &top.commands {
        env.extend(help(bin, Some(c))?.env.keys().cloned());
    }
    Ok(env)
}

/// Whether a `MESHPAD_*` variable is read by `known`.
fn env_known(name: &str, known: &BTreeSet<String>) -> bool {
    known.contains(name)
}

// ---------------------------------------------------------------------------------------------
// the workspace

/// Workspace packages and the binaries they build.
struct Workspace {
    packages: BTreeSet<String>,
    bins: BTreeSet<String>,
}

fn workspace() -> &'static Workspace {
    static WS: OnceLock<Workspace> = OnceLock::new();
    WS.get_or_init(|| {
        let root = std::fs::read_to_string(repo().join("Cargo.toml")).unwrap();
        let members: Vec<String> = root
            .split("members = [")
            .nth(1)
            .and_then(|s| s.split(']').next())
            .unwrap()
            .split(',')
            .map(|m| m.trim().trim_matches('"').to_owned())
            .filter(|m| !m.is_empty())
            .collect();
        let mut ws = Workspace {
            packages: BTreeSet::new(),
            bins: BTreeSet::new(),
        };
        for m in members {
            let manifest = std::fs::read_to_string(repo().join(&m).join("Cargo.toml")).unwrap();
            let mut section = String::new();
            let mut package = None;
            let mut explicit = false;
            for line in manifest.lines().map(str::trim) {
                if line.starts_with('[') {
                    section = line.to_owned();
                    continue;
                }
                let Some(name) = line
                    .strip_prefix("name")
                    .map(str::trim_start)
                    .and_then(|l| l.strip_prefix('='))
                    .map(|l| l.trim().trim_matches('"').to_owned())
                else {
                    continue;
                };
                if section == "[package]" {
                    package = Some(name);
                } else if section == "[[bin]]" {
                    explicit = true;
                    ws.bins.insert(name);
                }
            }
            let package = package.unwrap();
            if !explicit && repo().join(&m).join("src/main.rs").is_file() {
                ws.bins.insert(package.clone());
            }
            ws.packages.insert(package);
        }
        ws
    })
}

// ---------------------------------------------------------------------------------------------
// Dockerfiles

#[derive(Debug, Clone)]
struct Instr {
    op: String,
    rest: String,
}

#[derive(Debug)]
struct Stage {
    /// The FROM argument, variables not substituted.
    from: String,
    name: Option<String>,
    instrs: Vec<Instr>,
}

#[derive(Debug)]
struct Dockerfile {
    path: PathBuf,
    /// ARGs declared before the first FROM, with their defaults.
    args: BTreeMap<String, String>,
    stages: Vec<Stage>,
}

/// One COPY or ADD.
#[derive(Debug)]
struct Copy {
    from: Option<String>,
    srcs: Vec<String>,
    dest: String,
}

impl Dockerfile {
    fn read(path: &Path) -> Result<Dockerfile> {
        let text = std::fs::read_to_string(path)?;
        let mut logical = Vec::new();
        let mut cur = String::new();
        for line in text.lines() {
            let t = line.trim();
            if t.starts_with('#') || (t.is_empty() && cur.is_empty()) {
                continue;
            }
            if let Some(body) = t.strip_suffix('\\') {
                cur.push_str(body);
                cur.push(' ');
            } else {
                cur.push_str(t);
                logical.push(std::mem::take(&mut cur));
            }
        }
        let mut df = Dockerfile {
            path: path.to_owned(),
            args: BTreeMap::new(),
            stages: Vec::new(),
        };
        for l in logical.into_iter().filter(|l| !l.trim().is_empty()) {
            let (op, rest) = l.split_once(char::is_whitespace).unwrap_or((&l, ""));
            let op = op.to_ascii_uppercase();
            let rest = rest.trim().to_owned();
            if op == "FROM" {
                let words: Vec<&str> = rest
                    .split_whitespace()
                    .filter(|w| !w.starts_with("--"))
                    .collect();
                let name = match words.as_slice() {
                    [_, as_, n] if as_.eq_ignore_ascii_case("as") => Some(n.to_string()),
                    _ => None,
                };
                df.stages.push(Stage {
                    from: words.first().copied().unwrap_or_default().to_owned(),
                    name,
                    instrs: Vec::new(),
                });
            } else if let Some(stage) = df.stages.last_mut() {
                stage.instrs.push(Instr { op, rest });
            } else if op == "ARG" {
                let (k, v) = rest.split_once('=').unwrap_or((&rest, ""));
                df.args.insert(k.trim().to_owned(), v.trim().to_owned());
            }
        }
        Ok(df)
    }

    fn stage(&self, name: &str) -> Option<&Stage> {
        self.stages.iter().find(|s| s.name.as_deref() == Some(name))
    }

    /// `name` and the stages it is built on, the root first; `vars` override the ARG defaults.
    fn chain(&self, name: &str, vars: &BTreeMap<String, String>) -> Vec<&Stage> {
        let mut all = self.args.clone();
        all.extend(vars.iter().map(|(k, v)| (k.clone(), v.clone())));
        let mut chain = Vec::new();
        let mut at = self.stage(name);
        while let Some(s) = at {
            chain.push(s);
            at = self.stage(&substitute(&s.from, &all));
            if chain.len() > self.stages.len() {
                break;
            }
        }
        chain.reverse();
        chain
    }
}

fn substitute(s: &str, vars: &BTreeMap<String, String>) -> String {
    let mut out = s.to_owned();
    for (k, v) in vars {
        out = out
            .replace(&format!("${{{k}}}"), v)
            .replace(&format!("${k}"), v);
    }
    out
}

/// The instructions of a stage chain with operation `op`, in order.
fn instrs<'a>(chain: &[&'a Stage], op: &str) -> Vec<&'a Instr> {
    chain
        .iter()
        .flat_map(|s| s.instrs.iter())
        .filter(|i| i.op == op)
        .collect()
}

/// The exec form (`["a", "b"]`) or shell form of ENTRYPOINT/CMD as words.
fn words(rest: &str) -> Vec<String> {
    serde_json::from_str::<Vec<String>>(rest)
        .unwrap_or_else(|_| rest.split_whitespace().map(str::to_owned).collect())
}

fn last_words(chain: &[&Stage], op: &str) -> Option<Vec<String>> {
    instrs(chain, op).last().map(|i| words(&i.rest))
}

fn env_of(chain: &[&Stage]) -> BTreeMap<String, String> {
    let mut env = BTreeMap::new();
    for i in instrs(chain, "ENV") {
        if i.rest.contains('=') {
            for kv in i.rest.split_whitespace() {
                if let Some((k, v)) = kv.split_once('=') {
                    env.insert(k.to_owned(), v.trim_matches('"').to_owned());
                }
            }
        } else if let Some((k, v)) = i.rest.split_once(char::is_whitespace) {
            env.insert(k.to_owned(), v.trim().to_owned());
        }
    }
    env
}

fn copies(stage: &Stage) -> Vec<Copy> {
    stage
        .instrs
        .iter()
        .filter(|i| i.op == "COPY" || i.op == "ADD")
        .map(|i| {
            let mut from = None;
            let mut paths = Vec::new();
            let list = serde_json::from_str::<Vec<String>>(&i.rest).ok();
            let toks =
                list.unwrap_or_else(|| i.rest.split_whitespace().map(str::to_owned).collect());
            for t in toks {
                if let Some(f) = t.strip_prefix("--from=") {
                    from = Some(f.to_owned());
                } else if !t.starts_with("--") {
                    paths.push(t);
                }
            }
            let dest = paths.pop().unwrap_or_default();
            Copy {
                from,
                srcs: paths,
                dest,
            }
        })
        .collect()
}

/// The user id a USER instruction names (`10001:10001` -> 10001), if numeric.
fn uid(user: &str) -> Option<u32> {
    user.split(':').next()?.parse().ok()
}

/// The Dockerfiles under deploy/.
fn dockerfiles() -> Vec<PathBuf> {
    fn walk(dir: &Path, out: &mut Vec<PathBuf>) {
        for e in std::fs::read_dir(dir).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                walk(&p, out);
            } else {
                let name = p.file_name().unwrap().to_string_lossy();
                if name.starts_with("Dockerfile") && !name.ends_with(".dockerignore") {
                    out.push(p);
                }
            }
        }
    }
    let mut out = Vec::new();
    walk(&deploy(), &mut out);
    out.sort();
    out
}

/// The Dockerfile that has a target named `stage`.
fn dockerfile_with(stage: &str) -> Option<Arc<Dockerfile>> {
    static ALL: OnceLock<Vec<Arc<Dockerfile>>> = OnceLock::new();
    ALL.get_or_init(|| {
        dockerfiles()
            .iter()
            .map(|p| Arc::new(Dockerfile::read(p).unwrap()))
            .collect()
    })
    .iter()
    .find(|d| d.stage(stage).is_some())
    .cloned()
}

/// The ignore rules that apply to a build with `dockerfile` and the repository as context:
/// BuildKit's `<Dockerfile>.dockerignore` beside it, else `.dockerignore` at the context root.
fn ignore_rules(dockerfile: &Path) -> Option<(PathBuf, Vec<(bool, String)>)> {
    let beside = PathBuf::from(format!("{}.dockerignore", dockerfile.display()));
    let file = [beside, repo().join(".dockerignore")]
        .into_iter()
        .find(|p| p.is_file())?;
    let rules = std::fs::read_to_string(&file)
        .ok()?
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .map(|l| match l.strip_prefix('!') {
            Some(p) => (false, norm_pattern(p)),
            None => (true, norm_pattern(l)),
        })
        .collect();
    Some((file, rules))
}

fn norm_pattern(p: &str) -> String {
    p.trim()
        .trim_start_matches("./")
        .trim_start_matches('/')
        .trim_end_matches('/')
        .to_owned()
}

/// Whether the context path `path` (relative, `/`-separated) is excluded by `rules` (the last
/// matching rule wins; a rule matching a parent directory excludes what is under it).
fn ignored(rules: &[(bool, String)], path: &str) -> bool {
    let parts: Vec<&str> = path
        .split('/')
        .filter(|p| !p.is_empty() && *p != ".")
        .collect();
    let mut out = false;
    for (exclude, pattern) in rules {
        let pat: Vec<&str> = pattern.split('/').collect();
        if (1..=parts.len()).any(|n| glob_parts(&pat, &parts[..n])) {
            out = *exclude;
        }
    }
    out
}

fn glob_parts(pat: &[&str], path: &[&str]) -> bool {
    match (pat.first(), path.first()) {
        (None, None) => true,
        (Some(&"**"), _) => {
            glob_parts(&pat[1..], path) || (!path.is_empty() && glob_parts(pat, &path[1..]))
        }
        (Some(p), Some(s)) => glob(p.as_bytes(), s.as_bytes()) && glob_parts(&pat[1..], &path[1..]),
        _ => false,
    }
}

fn glob(p: &[u8], s: &[u8]) -> bool {
    match (p.first(), s.first()) {
        (None, None) => true,
        (Some(b'*'), _) => glob(&p[1..], s) || (!s.is_empty() && glob(p, &s[1..])),
        (Some(b'?'), Some(_)) => glob(&p[1..], &s[1..]),
        (Some(a), Some(b)) => a == b && glob(&p[1..], &s[1..]),
        _ => false,
    }
}

// ---------------------------------------------------------------------------------------------
// rendered objects

fn get<'a>(v: &'a Value, pointer: &str) -> &'a Value {
    static NULL: Value = Value::Null;
    v.pointer(pointer).unwrap_or(&NULL)
}

fn text<'a>(v: &'a Value, pointer: &str) -> &'a str {
    get(v, pointer).as_str().unwrap_or_default()
}

fn list<'a>(v: &'a Value, pointer: &str) -> &'a [Value] {
    get(v, pointer)
        .as_array()
        .map(Vec::as_slice)
        .unwrap_or_default()
}

fn id(doc: &Value) -> String {
    format!("{}/{}", text(doc, "/kind"), text(doc, "/metadata/name"))
}

fn labels(v: &Value) -> BTreeMap<String, String> {
    get(v, "/metadata/labels")
        .as_object()
        .map(|m| {
            m.iter()
                .map(|(k, v)| (k.clone(), v.as_str().unwrap_or_default().to_owned()))
                .collect()
        })
        .unwrap_or_default()
}

/// Whether a label selector (`matchLabels` only) selects `labels`; an empty selector selects all.
fn selects(selector: &Value, labels: &BTreeMap<String, String>) -> Result<bool> {
    ensure!(
        get(selector, "/matchExpressions").is_null(),
        "matchExpressions are not checked here; use matchLabels"
    );
    let m = get(selector, "/matchLabels")
        .as_object()
        .or(selector.as_object());
    Ok(m.into_iter()
        .flatten()
        .filter(|(k, _)| *k != "matchLabels")
        .all(|(k, v)| labels.get(k).map(String::as_str) == v.as_str()))
}

/// A Deployment's or Job's pod template.
struct Workload<'a> {
    doc: &'a Value,
    template: &'a Value,
}

impl Workload<'_> {
    fn id(&self) -> String {
        id(self.doc)
    }

    fn name(&self) -> &str {
        text(self.doc, "/metadata/name")
    }

    fn pod_labels(&self) -> BTreeMap<String, String> {
        labels(self.template)
    }

    fn spec(&self) -> &Value {
        get(self.template, "/spec")
    }

    fn containers(&self) -> &[Value] {
        list(self.template, "/spec/containers")
    }
}

fn workloads(docs: &[Value]) -> Vec<Workload<'_>> {
    docs.iter()
        .filter_map(|d| {
            let template = match text(d, "/kind") {
                "Deployment" | "StatefulSet" | "DaemonSet" | "Job" => get(d, "/spec/template"),
                "CronJob" => get(d, "/spec/jobTemplate/spec/template"),
                _ => return None,
            };
            Some(Workload { doc: d, template })
        })
        .collect()
}

fn of_kind<'a>(docs: &'a [Value], kind: &str) -> Vec<&'a Value> {
    docs.iter().filter(|d| text(d, "/kind") == kind).collect()
}

/// A port number of an `IntOrString` that names or numbers one of `container`'s ports.
fn resolve_port(port: &Value, container: &Value) -> Option<u16> {
    let ports = list(container, "/ports");
    match port {
        Value::Number(n) => {
            let n = n.as_u64()? as u16;
            ports
                .iter()
                .any(|p| get(p, "/containerPort").as_u64() == Some(n.into()))
                .then_some(n)
        }
        Value::String(name) => ports
            .iter()
            .find(|p| text(p, "/name") == name)
            .and_then(|p| get(p, "/containerPort").as_u64())
            .map(|n| n as u16),
        _ => None,
    }
}

/// `host:port` of an address a service binds, and whether the host accepts outside
/// connections (0.0.0.0 or [::]).
fn bind_port(addr: &str) -> Option<(u16, bool)> {
    let a: std::net::SocketAddr = addr.parse().ok()?;
    Some((a.port(), a.ip().is_unspecified()))
}

/// Kubernetes CPU quantity in cores (`2`, `500m`).
fn cores(q: &Value) -> Option<f64> {
    let s = match q {
        Value::Number(n) => return n.as_f64(),
        Value::String(s) => s,
        _ => return None,
    };
    match s.strip_suffix('m') {
        Some(m) => m.parse::<f64>().ok().map(|m| m / 1000.0),
        None => s.parse().ok(),
    }
}

/// A container, understood through the binary it runs and that binary's `--help`.
struct Run {
    who: String,
    binary: String,
    sub: Option<String>,
    help: Arc<Help>,
    /// Flag -> value (None for a switch) as the container's argv sets them.
    flags: BTreeMap<String, Option<String>>,
    /// Flags as written, for the existence check.
    written: Vec<String>,
    positionals: Vec<String>,
    /// The container's environment: the image's ENV, then the container's.
    env: BTreeMap<String, String>,
    /// The image's final stage user id.
    image_uid: Option<u32>,
    /// Where the image's stage copies files to (destination paths), and from what sources.
    image_copies: Vec<Copy>,
}

impl Run {
    /// What `flag` is in effect: argv, else its environment variable, else its default.
    fn setting(&self, flag: &str) -> Option<String> {
        if let Some(v) = self.flags.get(flag) {
            return v.clone();
        }
        if let Some((var, _)) = self.help.env.iter().find(|(_, f)| *f == flag) {
            if let Some(v) = self.env.get(var) {
                return Some(v.clone());
            }
        }
        self.help.defaults.get(flag).cloned()
    }

    fn number(&self, flag: &str) -> Option<f64> {
        self.setting(flag)?.parse().ok()
    }
}

/// The image reference `meshpad/addition:0.1.0-gpu` as (stage `addition`, variant `gpu`).
fn image_stage(image: &str) -> (String, Option<String>) {
    let (name, tag) = image.rsplit_once(':').unwrap_or((image, ""));
    let stage = name.rsplit('/').next().unwrap_or(name).to_owned();
    let variant = tag.rsplit_once('-').map(|(_, v)| v.to_owned());
    (stage, variant)
}

/// Understands `container` of `w`, or says why it cannot.
fn run_of(w: &Workload, container: &Value, p: &mut Problems) -> Option<Run> {
    let who = format!("{} container {}", w.id(), text(container, "/name"));
    let image = text(container, "/image");
    let (stage, variant) = image_stage(image);
    let Some(df) = dockerfile_with(&stage) else {
        p.add(format!("{who}: image {image:?} is no target of a Dockerfile under deploy/ (no stage {stage:?})"));
        return None;
    };
    let mut vars = BTreeMap::new();
    if let Some(v) = variant {
        vars.insert("VARIANT".to_owned(), v);
    }
    let chain = df.chain(&stage, &vars);
    let entrypoint = last_words(&chain, "ENTRYPOINT").unwrap_or_default();
    let cmd = last_words(&chain, "CMD").unwrap_or_default();
    let strings = |ptr: &str| -> Option<Vec<String>> {
        get(container, ptr).as_array().map(|a| {
            a.iter()
                .map(|v| {
                    v.as_str()
                        .map(str::to_owned)
                        .unwrap_or_else(|| v.to_string())
                })
                .collect()
        })
    };
    let command = strings("/command");
    let args = strings("/args");
    // Kubernetes: command replaces ENTRYPOINT (and drops CMD); args replace CMD.
    let argv: Vec<String> = match (&command, &args) {
        (Some(c), Some(a)) => c.iter().chain(a).cloned().collect(),
        (Some(c), None) => c.clone(),
        (None, Some(a)) => entrypoint.iter().chain(a).cloned().collect(),
        (None, None) => entrypoint.iter().chain(&cmd).cloned().collect(),
    };
    let Some(exe) = argv.first() else {
        p.add(format!(
            "{who}: runs nothing (no command and no ENTRYPOINT in stage {stage})"
        ));
        return None;
    };
    if let (Some(c), Some(e)) = (command.as_ref().and_then(|c| c.first()), entrypoint.first()) {
        p.check(c == e, || {
            format!(
                "{who}: command {c} is not the image's ENTRYPOINT {e} (stage {stage} of {})",
                df.path.display()
            )
        });
    }
    let binary = exe.rsplit('/').next().unwrap_or(exe).to_owned();
    if !workspace().bins.contains(&binary) {
        p.add(format!(
            "{who}: runs {exe}, which is no [[bin]] of the workspace"
        ));
        return None;
    }
    let mut rest = &argv[1..];
    let top = match help(&binary, None) {
        Ok(h) => h,
        Err(e) => {
            p.add(format!("{who}: {e:#}"));
            return None;
        }
    };
    let mut sub = None;
    if !top.commands.is_empty() {
        match rest.first() {
            Some(s) if !s.starts_with('-') => {
                sub = Some(s.clone());
                rest = &rest[1..];
            }
            _ => {}
        }
    }
    let help = match sub.as_deref().map_or(Ok(top), |s| help(&binary, Some(s))) {
        Ok(h) => h,
        Err(e) => {
            p.add(format!("{who}: {e:#}"));
            return None;
        }
    };
    let mut flags = BTreeMap::new();
    let mut written = Vec::new();
    let mut positionals = Vec::new();
    let mut i = 0;
    while i < rest.len() {
        let t = &rest[i];
        if t.starts_with('-') && t.len() > 1 {
            let (name, value) = match t.split_once('=') {
                Some((n, v)) => (n.to_owned(), Some(v.to_owned())),
                None if help.valued.contains(t.as_str()) && i + 1 < rest.len() => {
                    i += 1;
                    (t.clone(), Some(rest[i].clone()))
                }
                None => (t.clone(), None),
            };
            written.push(name.clone());
            flags.insert(name, value);
        } else {
            positionals.push(t.clone());
        }
        i += 1;
    }
    let mut env = env_of(&chain);
    for e in list(container, "/env") {
        env.insert(text(e, "/name").to_owned(), text(e, "/value").to_owned());
    }
    let image_uid = instrs(&chain, "USER").last().and_then(|u| uid(&u.rest));
    let image_copies = chain.iter().flat_map(|s| copies(s)).collect();
    Some(Run {
        who,
        binary,
        sub,
        help,
        flags,
        written,
        positionals,
        env,
        image_uid,
        image_copies,
    })
}

/// The checks every container gets: flags and variables its binary takes, the image user,
/// the security context and resources.
fn check_container(w: &Workload, c: &Value, r: &Run, p: &mut Problems) {
    let who = &r.who;
    for f in &r.written {
        p.check(r.help.flags.contains(f), || {
            format!(
                "{who}: {} takes no {f} (see `{}{} --help`)",
                r.binary,
                r.binary,
                r.sub
                    .as_deref()
                    .map(|s| format!(" {s}"))
                    .unwrap_or_default()
            )
        });
    }
    let known: BTreeSet<String> = r.help.env.keys().cloned().collect();
    for e in list(c, "/env") {
        let name = text(e, "/name");
        if name.starts_with("MESHPAD_") {
            p.check(env_known(name, &known), || {
                format!("{who}: sets {name}, which {} does not read", r.binary)
            });
        }
    }
    // Security: non-root (the same user as the image), read-only root, no capabilities.
    let pod_sc = get(w.spec(), "/securityContext");
    let sc = get(c, "/securityContext");
    let either = |k: &str| {
        let v = get(sc, k);
        if v.is_null() {
            get(pod_sc, k)
        } else {
            v
        }
    };
    p.check(either("/runAsNonRoot") == &Value::Bool(true), || {
        format!("{who}: runAsNonRoot is not true")
    });
    let run_as = either("/runAsUser").as_u64();
    p.check(run_as.is_some_and(|u| u != 0), || {
        format!("{who}: no non-zero runAsUser")
    });
    p.check(
        r.image_uid.is_some_and(|u| u != 0) && run_as == r.image_uid.map(u64::from),
        || {
            format!(
                "{who}: runAsUser {run_as:?} is not the image's numeric non-root USER {:?}",
                r.image_uid
            )
        },
    );
    p.check(
        get(sc, "/readOnlyRootFilesystem") == &Value::Bool(true),
        || format!("{who}: readOnlyRootFilesystem is not true"),
    );
    p.check(
        get(sc, "/allowPrivilegeEscalation") == &Value::Bool(false),
        || format!("{who}: allowPrivilegeEscalation is not false"),
    );
    p.check(
        list(sc, "/capabilities/drop").iter().any(|d| d == "ALL"),
        || format!("{who}: capabilities.drop lacks ALL"),
    );
    for kind in ["requests", "limits"] {
        for res in ["cpu", "memory"] {
            p.check(
                !get(c, &format!("/resources/{kind}/{res}")).is_null(),
                || format!("{who}: no resources.{kind}.{res}"),
            );
        }
    }
    // Engine threads within the CPU the container may use.
    if let (Some(t), Some(limit)) = (
        r.number("--threads"),
        cores(get(c, "/resources/limits/cpu")),
    ) {
        p.check(t <= limit.ceil(), || {
            format!("{who}: --threads {t} is more than its CPU limit of {limit} cores")
        });
    }
    // The models a model service loads are in the image where --models points.
    if let Some((_, model)) = MODEL_OF.iter().find(|(b, _)| *b == r.binary) {
        match r
            .flags
            .get("--models")
            .cloned()
            .flatten()
            .or_else(|| r.env.get("MESHPAD_MODELS").cloned())
        {
            None => p.add(format!(
                "{who}: no --models (or MESHPAD_MODELS): the default is the build machine's path"
            )),
            Some(dir) => {
                let want = format!("{}/{model}", dir.trim_end_matches('/'));
                p.check(
                    r.image_copies.iter().any(|cp| {
                        cp.dest.trim_end_matches('/') == want
                            && cp.srcs.iter().any(|s| s.trim_end_matches('/') == format!("models/{model}"))
                    }),
                    || format!("{who}: --models {dir}, but its image copies no models/{model} to {want}"),
                );
            }
        }
    }
}

/// The checks a service container (one with --listen) gets; returns (gRPC, metrics) ports.
fn check_service(w: &Workload, c: &Value, r: &Run, p: &mut Problems) -> Option<(u16, u16)> {
    let who = &r.who;
    let listen = r.setting("--listen")?;
    let Some((grpc, open)) = bind_port(&listen) else {
        p.add(format!("{who}: --listen {listen:?} is no address"));
        return None;
    };
    p.check(open, || {
        format!(
            "{who}: --listen {listen} is not reachable from outside the pod (bind 0.0.0.0 or [::])"
        )
    });
    let metrics = match r.setting("--metrics-listen").as_deref().map(bind_port) {
        Some(Some((port, open))) => {
            p.check(open, || {
                format!("{who}: --metrics-listen is not reachable from outside the pod")
            });
            port
        }
        _ => {
            p.add(format!(
                "{who}: no --metrics-listen address: nothing to scrape, nothing to scale on"
            ));
            return None;
        }
    };
    // The plain-text health port, when the gRPC port speaks TLS.
    let health = r
        .setting("--health-listen")
        .as_deref()
        .and_then(bind_port)
        .map(|(port, _)| port);
    // Ports the container declares are the ones it binds.
    let ports = list(c, "/ports");
    for port in ports {
        let n = get(port, "/containerPort").as_u64().unwrap_or_default() as u16;
        let name = text(port, "/name");
        p.check(n == grpc || n == metrics || Some(n) == health, || {
            format!("{who}: containerPort {n} ({name}) is neither --listen ({grpc}) nor --metrics-listen ({metrics}) nor --health-listen ({health:?})")
        });
        match name {
            "health" => p.check(Some(n) == health, || {
                format!("{who}: port health is {n}, --health-listen binds {health:?}")
            }),
            "grpc" => p.check(n == grpc, || {
                format!("{who}: port grpc is {n}, --listen binds {grpc}")
            }),
            "metrics" => p.check(n == metrics, || {
                format!("{who}: port metrics is {n}, --metrics-listen binds {metrics}")
            }),
            "" => p.add(format!("{who}: containerPort {n} has no name")),
            _ => {}
        }
    }
    for (name, n) in [("grpc", grpc), ("metrics", metrics)] {
        p.check(
            ports.iter().any(|q| {
                text(q, "/name") == name && get(q, "/containerPort").as_u64() == Some(n.into())
            }),
            || format!("{who}: no containerPort named {name} ({n})"),
        );
    }
    // Probes ask the gRPC port.
    let model = MODEL_OF.iter().any(|(b, _)| *b == r.binary);
    for probe in ["readinessProbe", "livenessProbe", "startupProbe"] {
        let pr = get(c, &format!("/{probe}"));
        if pr.is_null() {
            // Only the orchestrator may do without a startupProbe: it loads no weights.
            p.check(probe == "startupProbe" && !model, || {
                format!("{who}: no {probe}")
            });
            continue;
        }
        let grpc_port = get(pr, "/grpc/port");
        let tcp_port = get(pr, "/tcpSocket/port");
        let (kind, port) = if !grpc_port.is_null() {
            ("grpc", grpc_port)
        } else if !tcp_port.is_null() {
            ("tcpSocket", tcp_port)
        } else {
            p.add(format!(
                "{who}: {probe} is neither a grpc nor a tcpSocket probe"
            ));
            continue;
        };
        let n = match port {
            Value::Number(n) => n.as_u64().map(|n| n as u16),
            _ => resolve_port(port, c),
        };
        // Kubernetes' gRPC probes speak no TLS: behind --tls-cert they must ask the
        // plain-text --health-listen port, else they ask --listen.
        let tls = r.setting("--tls-cert").is_some();
        if kind == "grpc" && tls {
            p.check(health.is_some() && n == health, || {
                format!("{who}: {probe} grpc port {port} speaks TLS (--tls-cert); probes need the plain-text --health-listen port ({health:?})")
            });
        } else {
            p.check(n == Some(grpc) || (n.is_some() && n == health), || {
                format!("{who}: {probe} {kind} port {port} is neither the --listen port {grpc} nor --health-listen ({health:?})")
            });
        }
        // Readiness must be the service's own health (NOT_SERVING until warm and while
        // draining); so must the model services' startup and liveness.
        p.check(
            kind == "grpc" || !(probe == "readinessProbe" || model),
            || format!("{who}: {probe} must be a grpc probe (grpc.health.v1)"),
        );
    }
    // The drain finishes before the kubelet kills the container.
    let grace = get(w.spec(), "/terminationGracePeriodSeconds")
        .as_f64()
        .unwrap_or(30.0);
    let drain = r.number("--drain-grace-secs").unwrap_or(0.0)
        + r.number("--drain-timeout-secs").unwrap_or(0.0);
    p.check(grace > drain, || {
        format!("{who}: terminationGracePeriodSeconds {grace} is not longer than the drain ({drain} s: --drain-grace-secs + --drain-timeout-secs)")
    });
    // Prometheus finds the metrics port.
    let ann = |k: &str| {
        text(
            w.template,
            &format!("/metadata/annotations/{}", k.replace('/', "~1")),
        )
        .to_owned()
    };
    p.check(ann("prometheus.io/scrape") == "true", || {
        format!("{} has no prometheus.io/scrape: \"true\"", w.id())
    });
    p.check(ann("prometheus.io/port") == metrics.to_string(), || {
        format!(
            "{}: prometheus.io/port {:?} is not the --metrics-listen port {metrics}",
            w.id(),
            ann("prometheus.io/port")
        )
    });
    p.check(ann("prometheus.io/path") == "/metrics", || {
        format!("{}: prometheus.io/path is not /metrics", w.id())
    });
    Some((grpc, metrics))
}

/// What the overlay's service containers are: deployment name -> (binary, gRPC port, metrics port).
struct Deployed {
    by_name: BTreeMap<String, (String, u16, u16)>,
}

impl Deployed {
    fn binary_of(&self, deployment: &str) -> Option<&str> {
        self.by_name.get(deployment).map(|(b, _, _)| b.as_str())
    }
}

/// Checks every workload's containers in `docs`; returns the service deployments found.
fn check_workloads(docs: &[Value], p: &mut Problems) -> Deployed {
    let mut by_name = BTreeMap::new();
    for w in workloads(docs) {
        for c in w.containers() {
            let Some(r) = run_of(&w, c, p) else { continue };
            check_container(&w, c, &r, p);
            if r.help.flags.contains("--listen") {
                if let Some((g, m)) = check_service(&w, c, &r, p) {
                    by_name.insert(w.name().to_owned(), (r.binary.clone(), g, m));
                }
            }
        }
    }
    Deployed { by_name }
}

/// The workloads a selector picks.
fn selected<'a>(
    docs: &'a [Value],
    selector: &Value,
    p: &mut Problems,
    who: &str,
) -> Vec<Workload<'a>> {
    workloads(docs)
        .into_iter()
        .filter(|w| match selects(selector, &w.pod_labels()) {
            Ok(s) => s,
            Err(e) => {
                p.add(format!("{who}: {e}"));
                false
            }
        })
        .collect()
}

/// `http://HOST:PORT` as (HOST, PORT).
fn url_host_port(url: &str) -> Option<(String, u16)> {
    let rest = url
        .strip_prefix("http://")
        .or_else(|| url.strip_prefix("https://"))?;
    let rest = rest.trim_end_matches('/');
    let (host, port) = rest.rsplit_once(':')?;
    Some((host.to_owned(), port.parse().ok()?))
}

/// Checks that `url` reaches `binary`'s gRPC port through a Service of `docs`; `headless`:
/// that Service must be headless.
fn check_url(
    docs: &[Value],
    who: &str,
    url: &str,
    binary: &str,
    headless: bool,
    deployed: &Deployed,
    p: &mut Problems,
) {
    let Some((host, port)) = url_host_port(url) else {
        p.add(format!("{who}: {url:?} is not http(s)://HOST:PORT"));
        return;
    };
    let mut labels = host.split('.');
    let service = labels.next().unwrap_or_default();
    if let Some(ns) = labels.next() {
        p.check(ns == NAMESPACE, || {
            format!("{who}: {url} names namespace {ns}, the services are in {NAMESPACE}")
        });
    }
    let Some(svc) = of_kind(docs, "Service")
        .into_iter()
        .find(|s| text(s, "/metadata/name") == service)
    else {
        p.add(format!("{who}: {url} names no Service ({service})"));
        return;
    };
    if headless {
        p.check(text(svc, "/spec/clusterIP") == "None", || {
            format!("{who}: {url}: Service {service} is not headless (clusterIP: None), so the client cannot balance over its pods")
        });
    }
    let Some(sp) = list(svc, "/spec/ports")
        .iter()
        .find(|sp| get(sp, "/port").as_u64() == Some(port.into()))
    else {
        p.add(format!(
            "{who}: {url}: Service {service} has no port {port}"
        ));
        return;
    };
    let target = if get(sp, "/targetPort").is_null() {
        get(sp, "/port")
    } else {
        get(sp, "/targetPort")
    };
    let pods = selected(docs, get(svc, "/spec/selector"), p, &id(svc));
    p.check(!pods.is_empty(), || {
        format!("{who}: {url}: Service {service} selects no pods")
    });
    for w in pods {
        let Some((b, grpc, _)) = deployed.by_name.get(w.name()) else {
            p.add(format!(
                "{who}: {url}: Service {service} selects {}, which runs no service",
                w.id()
            ));
            continue;
        };
        p.check(b == binary, || {
            format!("{who}: {url} reaches {} running {b}, not {binary}", w.id())
        });
        let resolved = w.containers().iter().find_map(|c| resolve_port(target, c));
        p.check(resolved == Some(*grpc), || {
            format!("{who}: {url}: Service {service} port {port} targets {target} = {resolved:?}, not {b}'s --listen port {grpc}")
        });
    }
}

/// The services' metric-name source and the (seriesQuery, name) pairs the prometheus-adapter
/// rules of deploy/k8s/monitoring serve.
fn adapter() -> (String, Vec<(String, String)>) {
    let exported = std::fs::read_to_string(repo().join("services/server/src/metrics.rs")).unwrap();
    let monitoring = render("monitoring").unwrap();
    let adapter = of_kind(&monitoring, "ConfigMap")
        .into_iter()
        .find(|c| text(c, "/metadata/name").contains("adapter"))
        .expect("deploy/k8s/monitoring has no prometheus-adapter ConfigMap");
    let config = get(adapter, "/data")
        .as_object()
        .and_then(|d| d.values().next())
        .and_then(Value::as_str)
        .unwrap_or_default();
    let rules = yaml_to_json(config.as_bytes()).unwrap();
    let served: Vec<(String, String)> = list(&rules, "/0/rules")
        .iter()
        .map(|r| {
            (
                text(r, "/seriesQuery").to_owned(),
                text(r, "/name/as").to_owned(),
            )
        })
        .collect();
    (exported, served)
}

fn check_services(docs: &[Value], op: &mut Problems) {
    let deployed = check_workloads(docs, &mut Problems::default());
    for svc in of_kind(docs, "Service") {
        let who = id(svc);
        let pods = selected(docs, get(svc, "/spec/selector"), op, &who);
        op.check(!pods.is_empty(), || format!("{who} selects no pods"));
        for sp in list(svc, "/spec/ports") {
            let target = if get(sp, "/targetPort").is_null() {
                get(sp, "/port")
            } else {
                get(sp, "/targetPort")
            };
            for w in &pods {
                op.check(
                    w.containers()
                        .iter()
                        .any(|c| resolve_port(target, c).is_some()),
                    || {
                        format!(
                            "{who}: targetPort {target} is no containerPort of {}",
                            w.id()
                        )
                    },
                );
                if let Some((b, grpc, _)) = deployed.by_name.get(w.name()) {
                    let n = w.containers().iter().find_map(|c| resolve_port(target, c));
                    op.check(text(sp, "/name") != "grpc" || n == Some(*grpc), || {
                        format!("{who}: port grpc targets {n:?}, {b} listens on {grpc}")
                    });
                }
            }
        }
        // The model services are headless (the orchestrator balances over DNS); the
        // orchestrator's is not.
        let runs: BTreeSet<&str> = pods
            .iter()
            .filter_map(|w| deployed.binary_of(w.name()))
            .collect();
        let headless = text(svc, "/spec/clusterIP") == "None";
        if runs.iter().any(|b| MODEL_OF.iter().any(|(m, _)| m == b)) {
            op.check(headless, || {
                format!("{who} fronts a model service and is not headless")
            });
        }
        if runs.contains(ORCHESTRATOR) {
            op.check(!headless, || {
                format!("{who} fronts the orchestrator and is headless")
            });
        }
    }
    // The orchestrator's --addition and --deletion name those Services and their ports.
    for w in workloads(docs) {
        for c in w.containers() {
            let Some(r) = run_of(&w, c, &mut Problems::default()) else {
                continue;
            };
            if r.binary != ORCHESTRATOR {
                continue;
            }
            for (flag, bin) in [
                ("--addition", "meshpad-addition"),
                ("--deletion", "meshpad-deletion"),
            ] {
                match r.setting(flag) {
                    Some(url) => check_url(
                        docs,
                        &format!("{} {flag}", r.who),
                        &url,
                        bin,
                        true,
                        &deployed,
                        op,
                    ),
                    None => op.add(format!("{}: no {flag}", r.who)),
                }
            }
        }
    }
}

fn check_autoscaling(docs: &[Value], op: &mut Problems) {
    let (exported, served) = adapter();
    let deployed = check_workloads(docs, &mut Problems::default());
    for (bin, metric) in HPA_METRIC_OF {
        let deployments: Vec<&String> = deployed
            .by_name
            .iter()
            .filter(|(_, (b, _, _))| b == bin)
            .map(|(n, _)| n)
            .collect();
        for d in deployments {
            let hpas: Vec<&Value> = of_kind(docs, "HorizontalPodAutoscaler")
                .into_iter()
                .filter(|h| {
                    text(h, "/spec/scaleTargetRef/kind") == "Deployment"
                        && text(h, "/spec/scaleTargetRef/name") == d
                })
                .collect();
            let [hpa] = hpas.as_slice() else {
                op.add(format!(
                    "Deployment/{d} ({bin}) has {} HorizontalPodAutoscalers, not one",
                    hpas.len()
                ));
                continue;
            };
            let who = id(hpa);
            op.check(text(hpa, "/apiVersion") == "autoscaling/v2", || {
                format!("{who} is not autoscaling/v2")
            });
            let metrics = list(hpa, "/spec/metrics");
            let pods: Vec<&str> = metrics
                .iter()
                .filter(|m| text(m, "/type") == "Pods")
                .map(|m| text(m, "/pods/metric/name"))
                .collect();
            op.check(pods == [*metric], || {
                format!("{who}: Pods metrics {pods:?}, expected [{metric}] (queue depth)")
            });
            op.check(
                metrics.iter().any(|m| {
                    text(m, "/type") == "Resource"
                        && text(m, "/resource/name") == "cpu"
                        && text(m, "/resource/target/type") == "Utilization"
                }),
                || format!("{who}: no CPU utilisation metric beside the queue depth"),
            );
            for part in ["scaleUp", "scaleDown"] {
                op.check(
                    !get(hpa, &format!("/spec/behavior/{part}")).is_null(),
                    || format!("{who}: no behavior.{part}"),
                );
            }
            let min = get(hpa, "/spec/minReplicas").as_u64().unwrap_or(1);
            let max = get(hpa, "/spec/maxReplicas").as_u64().unwrap_or(0);
            op.check(min >= 1 && min <= max, || {
                format!("{who}: minReplicas {min}, maxReplicas {max}")
            });
            // Utilisation is relative to the requests.
            let w = workloads(docs)
                .into_iter()
                .find(|w| text(w.doc, "/kind") == "Deployment" && w.name() == d)
                .unwrap();
            for c in w.containers() {
                op.check(!get(c, "/resources/requests/cpu").is_null(), || {
                    format!(
                        "{who}: {} container {} has no CPU request",
                        w.id(),
                        text(c, "/name")
                    )
                });
            }
        }
    }
    for hpa in of_kind(docs, "HorizontalPodAutoscaler") {
        let who = id(hpa);
        let target = text(hpa, "/spec/scaleTargetRef/name");
        op.check(deployed.by_name.contains_key(target), || {
            format!("{who} scales {target}, no service Deployment")
        });
        for m in list(hpa, "/spec/metrics")
            .iter()
            .filter(|m| text(m, "/type") == "Pods")
        {
            let name = text(m, "/pods/metric/name");
            op.check(exported.contains(&format!("\"{name}\"")), || {
                format!("{who}: {name} is no metric the services export (services/server/src/metrics.rs)")
            });
            op.check(
                served
                    .iter()
                    .any(|(q, as_)| as_ == name && q.starts_with(name)),
                || format!("{who}: the prometheus-adapter rules serve no {name}"),
            );
        }
    }
    // Each service Deployment has a PodDisruptionBudget selecting its pods.
    for w in workloads(docs)
        .into_iter()
        .filter(|w| text(w.doc, "/kind") == "Deployment")
    {
        let pdbs: Vec<&Value> = of_kind(docs, "PodDisruptionBudget")
            .into_iter()
            .filter(|b| selects(get(b, "/spec/selector"), &w.pod_labels()).unwrap_or(false))
            .collect();
        op.check(pdbs.len() == 1, || {
            format!(
                "{} is covered by {} PodDisruptionBudgets, not one",
                w.id(),
                pdbs.len()
            )
        });
    }
}

fn check_network(docs: &[Value], op: &mut Problems) {
    let deployed = check_workloads(docs, &mut Problems::default());
    let orchestrators: BTreeSet<&str> = deployed
        .by_name
        .iter()
        .filter(|(_, (b, _, _))| b == ORCHESTRATOR)
        .map(|(n, _)| n.as_str())
        .collect();
    let all = workloads(docs);
    for w in &all {
        let Some((bin, grpc, metrics)) = deployed.by_name.get(w.name()) else {
            continue;
        };
        let model = MODEL_OF.iter().any(|(m, _)| m == bin);
        let policies: Vec<&Value> = of_kind(docs, "NetworkPolicy")
            .into_iter()
            .filter(|np| selects(get(np, "/spec/podSelector"), &w.pod_labels()).unwrap_or(false))
            .collect();
        if policies.is_empty() {
            op.check(!model, || {
                format!("{}: no NetworkPolicy selects it", w.id())
            });
            continue;
        }
        // (rule admits this port?, from peers) for every ingress rule.
        let mut admits = |port: u16| -> Vec<&Value> {
            let mut froms = Vec::new();
            for np in &policies {
                for rule in list(np, "/spec/ingress") {
                    let ports = list(rule, "/ports");
                    let hit = ports.is_empty()
                        || ports.iter().any(|q| {
                            let r = w
                                .containers()
                                .iter()
                                .find_map(|c| resolve_port(get(q, "/port"), c));
                            if r.is_none() {
                                op.add(format!(
                                    "{}: port {} is no containerPort of {}",
                                    id(np),
                                    get(q, "/port"),
                                    w.id()
                                ));
                            }
                            r == Some(port)
                        });
                    if hit {
                        froms.push(get(rule, "/from"));
                    }
                }
            }
            froms
        };
        let to_grpc = admits(*grpc);
        let to_metrics = admits(*metrics);
        op.check(!to_grpc.is_empty(), || {
            format!(
                "{}: no NetworkPolicy rule admits its gRPC port {grpc}",
                w.id()
            )
        });
        op.check(!to_metrics.is_empty(), || {
            format!(
                "{}: no NetworkPolicy rule admits its metrics port {metrics}",
                w.id()
            )
        });
        if !model {
            continue;
        }
        for from in to_grpc {
            let peers = from.as_array().map(Vec::as_slice).unwrap_or_default();
            op.check(!peers.is_empty(), || {
                format!("{}: its gRPC port {grpc} is open to every source", w.id())
            });
            for peer in peers {
                let only_pods = peer
                    .as_object()
                    .is_some_and(|m| m.len() == 1 && m.contains_key("podSelector"));
                let picks: BTreeSet<&str> = all
                    .iter()
                    .filter(|x| {
                        selects(get(peer, "/podSelector"), &x.pod_labels()).unwrap_or(false)
                    })
                    .map(|x| x.name())
                    .collect();
                op.check(only_pods && !picks.is_empty() && picks.is_subset(&orchestrators), || {
                    format!("{}: its gRPC port {grpc} is open to {peer} (pods {picks:?}), not only the orchestrator's pods", w.id())
                });
            }
        }
    }
}

/// Checks one Dockerfile (its build context the repository root); adds the targets it builds.
fn check_dockerfile(path: &Path, p: &mut Problems, targets: &mut BTreeSet<String>) {
    let ws = workspace();
    let df = Dockerfile::read(path).unwrap();
    let at = path
        .strip_prefix(repo())
        .unwrap_or(path)
        .display()
        .to_string();
    let Some((ignore_file, rules)) = ignore_rules(path) else {
        p.add(format!(
            "{at}: no {}.dockerignore beside it and no .dockerignore at the repository root",
            path.file_name().unwrap().to_string_lossy()
        ));
        return;
    };
    p.check(
        ignored(&rules, "target") && ignored(&rules, "target/release/meshpad"),
        || {
            format!(
                "{} does not exclude target/ from the build context",
                ignore_file.display()
            )
        },
    );
    let variants: Vec<String> = match df.args.get("VARIANT") {
        Some(_) => ["cpu", "gpu"].map(String::from).to_vec(),
        None => vec![String::new()],
    };
    for (i, s) in df.stages.iter().enumerate() {
        let sname = s.name.clone().unwrap_or_else(|| format!("#{i}"));
        for cp in copies(s) {
            match &cp.from {
                Some(f) => p.check(
                    df.stages[..i]
                        .iter()
                        .any(|e| e.name.as_deref() == Some(f.as_str())),
                    || format!("{at} stage {sname}: COPY --from={f} names no earlier stage"),
                ),
                None => {
                    for src in &cp.srcs {
                        let rel = src.trim_start_matches("./");
                        p.check(repo().join(rel).exists(), || {
                            format!(
                                "{at} stage {sname}: COPY {src}: no such path in the repository"
                            )
                        });
                        p.check(rel == "." || !ignored(&rules, rel), || {
                            format!(
                                "{at} stage {sname}: COPY {src}, which {} excludes",
                                ignore_file.display()
                            )
                        });
                    }
                }
            }
        }
        for run in s
            .instrs
            .iter()
            .filter(|i| i.op == "RUN" && i.rest.contains("cargo build"))
        {
            p.check(
                run.rest.contains("--locked") && run.rest.contains("--release"),
                || format!("{at} stage {sname}: cargo build without --locked --release"),
            );
            p.check(s.from.starts_with("rust:"), || {
                format!(
                    "{at} stage {sname}: builds on {}, not the official rust image",
                    s.from
                )
            });
            // The cargo command alone, not what the same RUN does after it.
            let cargo = run.rest.split("cargo build").nth(1).unwrap_or_default();
            let cargo = cargo.split(['&', ';', '|']).next().unwrap_or_default();
            let toks: Vec<&str> = cargo.split_whitespace().collect();
            for w in toks.windows(2) {
                if w[0] == "-p" || w[0] == "--package" {
                    p.check(ws.packages.contains(w[1]), || {
                        format!("{at}: cargo build -p {}: no such workspace package", w[1])
                    });
                }
                if w[0] == "--bin" {
                    p.check(ws.bins.contains(w[1]), || {
                        format!("{at}: cargo build --bin {}: no such binary", w[1])
                    });
                }
            }
        }
    }
    // The targets: named stages with an ENTRYPOINT of their own.
    for s in &df.stages {
        let Some(name) = s.name.as_deref() else {
            continue;
        };
        if s.instrs.iter().all(|i| i.op != "ENTRYPOINT") {
            continue;
        }
        targets.insert(name.to_owned());
        for v in &variants {
            let vars = BTreeMap::from([("VARIANT".to_owned(), v.clone())]);
            let chain = df.chain(name, &vars);
            let who = if v.is_empty() {
                format!("{at} target {name}")
            } else {
                format!("{at} target {name} (VARIANT={v})")
            };
            let root = chain.first().unwrap();
            let base = substitute(&root.from, &df.args);
            p.check(
                !base.contains('$') && (base.contains(':') || base.contains('/')),
                || format!("{who}: its base {base} is neither a stage nor an image reference"),
            );
            let entry = last_words(&chain, "ENTRYPOINT").unwrap_or_default();
            let cmd = last_words(&chain, "CMD").unwrap_or_default();
            let Some(exe) = entry.first() else { continue };
            let bin = exe.rsplit('/').next().unwrap().to_owned();
            if !ws.bins.contains(&bin) {
                p.add(format!(
                    "{who}: ENTRYPOINT {exe} is no [[bin]] of the workspace"
                ));
                continue;
            }
            let copied: Vec<Copy> = chain.iter().flat_map(|s| copies(s)).collect();
            p.check(
                copied.iter().any(|c| {
                    c.from.is_some()
                        && (c.dest == *exe
                            || c.dest.trim_end_matches('/')
                                == exe.rsplit_once('/').map(|x| x.0).unwrap_or_default())
                }),
                || format!("{who}: nothing copies the binary to {exe}"),
            );
            let h = help(&bin, None).unwrap();
            for f in entry[1..].iter().chain(&cmd).filter(|f| f.starts_with('-')) {
                let f = f.split('=').next().unwrap();
                p.check(h.flags.contains(f), || format!("{who}: {bin} takes no {f}"));
            }
            let known = all_env(&bin).unwrap();
            for k in env_of(&chain).keys().filter(|k| k.starts_with("MESHPAD_")) {
                p.check(env_known(k, &known), || {
                    format!("{who}: ENV {k}, which {bin} does not read")
                });
            }
            // --models in CMD points at the models the stage copies.
            if let (Some(i), Some((_, model))) = (
                cmd.iter().position(|f| f == "--models"),
                MODEL_OF.iter().find(|(b, _)| *b == bin),
            ) {
                let dir = cmd.get(i + 1).cloned().unwrap_or_default();
                p.check(
                    copied.iter().any(|c| {
                        c.dest.trim_end_matches('/')
                            == format!("{}/{model}", dir.trim_end_matches('/'))
                    }),
                    || format!("{who}: CMD --models {dir}, but no models/{model} is copied there"),
                );
            }
            match instrs(&chain, "USER").last() {
                None => p.add(format!("{who}: no USER: it runs as root")),
                Some(u) => p.check(uid(&u.rest).is_some_and(|u| u != 0), || {
                    format!(
                        "{who}: USER {} is not a numeric non-root id (runAsNonRoot needs a number)",
                        u.rest
                    )
                }),
            }
            let from = substitute(&root.from, &df.args);
            if v == "cpu" {
                p.check(
                    from.starts_with("debian:") && from.ends_with("-slim"),
                    || format!("{who}: runtime is {from}, not a debian slim image"),
                );
                let runs: String = instrs(&chain, "RUN")
                    .iter()
                    .map(|i| i.rest.as_str())
                    .collect();
                for pkg in ["mesa-vulkan-drivers", "libvulkan1"] {
                    p.check(runs.contains(pkg), || {
                        format!("{who}: installs no {pkg} (lavapipe)")
                    });
                }
            }
            if v == "gpu" {
                let env = env_of(&chain);
                let caps = env
                    .get("NVIDIA_DRIVER_CAPABILITIES")
                    .cloned()
                    .unwrap_or_default();
                p.check(caps.contains("graphics") && caps.contains("compute"), || {
                    format!("{who}: NVIDIA_DRIVER_CAPABILITIES {caps:?} lacks graphics or compute (the Vulkan driver needs both)")
                });
                let icd = copied
                    .iter()
                    .find(|c| c.dest.starts_with("/etc/vulkan/icd.d/"));
                match icd {
                    Some(c) => {
                        for src in &c.srcs {
                            let j: Value = serde_json::from_str(
                                &std::fs::read_to_string(repo().join(src)).unwrap_or_default(),
                            )
                            .unwrap_or_default();
                            p.check(text(&j, "/ICD/library_path").contains("nvidia"), || {
                                format!("{who}: {src} names no NVIDIA driver library")
                            });
                        }
                    }
                    None => p.check(from.starts_with("nvidia/"), || {
                        format!("{who}: no NVIDIA Vulkan ICD file and not an nvidia/ base image")
                    }),
                }
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// tests

#[test]
fn every_kustomization_renders_and_validates_against_the_kubernetes_schemas() {
    let all = kustomizations();
    for want in [
        "base",
        "overlays/cpu",
        "overlays/gpu",
        "batch",
        "monitoring",
    ] {
        assert!(
            all.iter().any(|k| k == want),
            "no kustomization in deploy/k8s/{want} (found {all:?})"
        );
    }
    // The validator runs under the python3 that reads the YAML (and that pip installed it for).
    let installed = Command::new("python3")
        .args(["-m", "kubernetes_validate", "--version"])
        .output()
        .is_ok_and(|o| o.status.success());
    assert!(
        installed,
        "kubernetes-validate is not installed for python3: \
         `python3 -m pip install -r deploy/requirements-test.txt`"
    );
    let mut p = Problems::default();
    for k in &all {
        let docs = render(k).unwrap();
        assert!(!docs.is_empty(), "deploy/k8s/{k} renders nothing");
        let file = tmp(&format!("{}.yaml", k.replace('/', "-")));
        for version in KUBERNETES_VERSIONS {
            let out = Command::new("python3")
                .args([
                    "-m",
                    "kubernetes_validate",
                    "--strict",
                    "--quiet",
                    "-k",
                    version,
                ])
                .arg(&file)
                .output()
                .unwrap();
            let said = format!(
                "{}{}",
                String::from_utf8_lossy(&out.stdout),
                String::from_utf8_lossy(&out.stderr)
            );
            p.check(out.status.success() && !said.contains("ERROR"), || {
                format!(
                    "deploy/k8s/{k} against Kubernetes {version}:\n{}",
                    said.trim()
                )
            });
            // Every object has a schema: an unknown kind would pass unchecked.
            p.check(!said.contains("WARN"), || {
                format!(
                    "deploy/k8s/{k} against Kubernetes {version}: {}",
                    said.trim()
                )
            });
        }
        // Labels and namespaces from kustomize.
        for d in docs.iter() {
            let l = labels(d);
            p.check(
                l.get("app.kubernetes.io/part-of").map(String::as_str) == Some("meshpad"),
                || {
                    format!(
                        "deploy/k8s/{k}: {} lacks app.kubernetes.io/part-of: meshpad",
                        id(d)
                    )
                },
            );
            p.check(l.contains_key("app.kubernetes.io/managed-by"), || {
                format!(
                    "deploy/k8s/{k}: {} lacks app.kubernetes.io/managed-by",
                    id(d)
                )
            });
            let kind = text(d, "/kind");
            if kind != "Namespace" {
                p.check(!text(d, "/metadata/namespace").is_empty(), || {
                    format!("deploy/k8s/{k}: {} has no namespace", id(d))
                });
            }
        }
    }
    p.finish("rendered manifests");
}

#[test]
fn service_containers_match_their_binaries_flags_and_ports() {
    let mut p = Problems::default();
    let overlays = overlays();
    assert!(
        overlays.len() >= 2,
        "expected the cpu and gpu overlays, found {overlays:?}"
    );
    for o in &overlays {
        let docs = render(o).unwrap();
        let mut op = Problems::default();
        let deployed = check_workloads(&docs, &mut op);
        for bin in ["meshpad-addition", "meshpad-deletion", ORCHESTRATOR] {
            op.check(deployed.by_name.values().any(|(b, _, _)| b == bin), || {
                format!("no Deployment runs {bin}")
            });
        }
        p.0.extend(op.0.into_iter().map(|m| format!("{o}: {m}")));
    }
    p.finish("containers against the binaries");
}

#[test]
fn services_reach_the_ports_the_containers_bind_and_the_orchestrator_finds_the_model_services() {
    let mut p = Problems::default();
    for o in overlays() {
        let mut op = Problems::default();
        check_services(&render(&o).unwrap(), &mut op);
        p.0.extend(op.0.into_iter().map(|m| format!("{o}: {m}")));
    }
    p.finish("Services and URLs");
}

#[test]
fn autoscalers_scale_the_model_services_on_exported_queue_gauges_served_by_the_adapter() {
    let mut p = Problems::default();
    for o in overlays() {
        let mut op = Problems::default();
        check_autoscaling(&render(&o).unwrap(), &mut op);
        p.0.extend(op.0.into_iter().map(|m| format!("{o}: {m}")));
    }
    p.finish("autoscaling");
}

#[test]
fn only_the_orchestrator_reaches_the_model_services_and_prometheus_reaches_the_metrics() {
    let mut p = Problems::default();
    for o in overlays() {
        let mut op = Problems::default();
        check_network(&render(&o).unwrap(), &mut op);
        p.0.extend(op.0.into_iter().map(|m| format!("{o}: {m}")));
    }
    p.finish("network policies");
}

#[test]
fn the_gpu_overlay_puts_the_model_services_on_gpus_and_the_cpu_overlay_does_not() {
    let mut p = Problems::default();
    for o in overlays() {
        let gpu = o.ends_with("gpu");
        let docs = render(&o).unwrap();
        let deployed = check_workloads(&docs, &mut Problems::default());
        for w in workloads(&docs) {
            let model = deployed
                .binary_of(w.name())
                .is_some_and(|b| MODEL_OF.iter().any(|(m, _)| *m == b));
            for c in w.containers() {
                let who = format!("{o}: {} container {}", w.id(), text(c, "/name"));
                let image = text(c, "/image");
                let (_, variant) = image_stage(image);
                let want = if gpu && model { "gpu" } else { "cpu" };
                p.check(variant.as_deref() == Some(want), || {
                    format!("{who}: image {image}, expected a -{want} tag")
                });
                let gpus = get(c, "/resources/limits/nvidia.com~1gpu");
                let env = |k: &str| {
                    list(c, "/env")
                        .iter()
                        .find(|e| text(e, "/name") == k)
                        .map(|e| text(e, "/value").to_owned())
                };
                if gpu && model {
                    p.check(
                        gpus.as_u64().is_some_and(|n| n >= 1)
                            || gpus.as_str().is_some_and(|n| n != "0"),
                        || format!("{who}: no nvidia.com/gpu limit"),
                    );
                    p.check(
                        get(w.spec(), "/nodeSelector")
                            .as_object()
                            .is_some_and(|m| !m.is_empty()),
                        || format!("{who}: no nodeSelector for GPU nodes"),
                    );
                    p.check(
                        list(w.spec(), "/tolerations")
                            .iter()
                            .any(|t| text(t, "/key") == "nvidia.com/gpu"),
                        || format!("{who}: no toleration of nvidia.com/gpu"),
                    );
                    let caps = env("NVIDIA_DRIVER_CAPABILITIES").unwrap_or_default();
                    p.check(caps.is_empty() || (caps.contains("graphics") && caps.contains("compute")), || {
                        format!("{who}: NVIDIA_DRIVER_CAPABILITIES {caps} lacks graphics or compute (Vulkan needs both)")
                    });
                } else {
                    p.check(gpus.is_null(), || format!("{who}: asks for nvidia.com/gpu"));
                }
            }
        }
    }
    p.finish("cpu and gpu overlays");
}

#[test]
fn the_batch_job_runs_meshpad_batch_sharded_over_an_indexed_job() {
    let docs = render("batch").unwrap();
    let mut p = Problems::default();
    let jobs = of_kind(&docs, "Job");
    assert_eq!(jobs.len(), 1, "deploy/k8s/batch should hold one Job");
    let job = jobs[0];
    let who = id(job);
    let spec = get(job, "/spec");
    p.check(text(spec, "/completionMode") == "Indexed", || {
        format!("{who}: completionMode is not Indexed")
    });
    let completions = get(spec, "/completions").as_u64().unwrap_or(0);
    let parallelism = get(spec, "/parallelism").as_u64().unwrap_or(1);
    p.check(completions >= 1, || format!("{who}: no completions"));
    p.check(parallelism >= 1 && parallelism <= completions, || {
        format!("{who}: parallelism {parallelism} with {completions} completions")
    });
    p.check(
        get(spec, "/backoffLimitPerIndex").as_u64().is_some(),
        || format!("{who}: no backoffLimitPerIndex"),
    );
    p.check(
        get(spec, "/maxFailedIndexes")
            .as_u64()
            .is_some_and(|m| m < completions),
        || format!("{who}: no maxFailedIndexes below completions"),
    );
    p.check(
        text(spec, "/template/spec/restartPolicy") == "Never",
        || format!("{who}: restartPolicy is not Never"),
    );
    let w = workloads(&docs)
        .into_iter()
        .find(|w| text(w.doc, "/kind") == "Job")
        .unwrap();
    let [c] = w.containers() else {
        panic!("{who}: expected one container")
    };
    let cname = text(c, "/name");
    let rules = list(spec, "/podFailurePolicy/rules");
    p.check(
        rules.iter().any(|r| {
            text(r, "/action") == "FailIndex"
                && text(r, "/onExitCodes/containerName") == cname
                && text(r, "/onExitCodes/operator") == "In"
                && list(r, "/onExitCodes/values") == [Value::from(2)]
        }),
        || format!("{who}: no podFailurePolicy rule failing the index on exit code 2 (bad input) of container {cname}"),
    );
    p.check(
        rules.iter().any(|r| {
            text(r, "/action") == "Ignore"
                && list(r, "/onPodConditions")
                    .iter()
                    .any(|c| text(c, "/type") == "DisruptionTarget")
        }),
        || format!("{who}: no podFailurePolicy rule ignoring DisruptionTarget"),
    );
    // What it runs: meshpad batch, with flags `meshpad batch --help` lists.
    let Some(r) = run_of(&w, c, &mut p) else {
        return p.finish("batch Job");
    };
    check_container(&w, c, &r, &mut p);
    p.check(
        r.binary == "meshpad" && r.sub.as_deref() == Some("batch"),
        || format!("{who}: runs {} {:?}, not meshpad batch", r.binary, r.sub),
    );
    let shards = r
        .env
        .get("MESHPAD_SHARDS")
        .cloned()
        .or_else(|| r.flags.get("--shards").cloned().flatten());
    p.check(
        shards.as_deref() == Some(completions.to_string().as_str()),
        || {
            format!(
                "{who}: MESHPAD_SHARDS (or --shards) is {shards:?}, completions is {completions}"
            )
        },
    );
    p.check(!r.flags.contains_key("--shard"), || {
        format!("{who}: sets --shard; each pod's index comes from JOB_COMPLETION_INDEX")
    });
    // The manifest and the output are on the claim mounted at their directory.
    let mounts: Vec<(String, String)> = list(c, "/volumeMounts")
        .iter()
        .map(|m| {
            (
                text(m, "/mountPath").to_owned(),
                text(m, "/name").to_owned(),
            )
        })
        .collect();
    let claims: BTreeSet<&str> = of_kind(&docs, "PersistentVolumeClaim")
        .into_iter()
        .map(|c| text(c, "/metadata/name"))
        .collect();
    let on_claim = |path: &str| -> bool {
        mounts
            .iter()
            .filter(|(m, _)| path.starts_with(&format!("{}/", m.trim_end_matches('/'))))
            .any(|(_, vol)| {
                list(w.spec(), "/volumes").iter().any(|v| {
                    text(v, "/name") == vol
                        && claims.contains(text(v, "/persistentVolumeClaim/claimName"))
                })
            })
    };
    match r.positionals.as_slice() {
        [manifest] => p.check(on_claim(manifest), || {
            format!("{who}: the manifest {manifest} is on no PersistentVolumeClaim of the render")
        }),
        other => p.add(format!(
            "{who}: expected one manifest argument, got {other:?}"
        )),
    }
    match r.setting("--out") {
        Some(out) => p.check(on_claim(&out), || {
            format!("{who}: --out {out} is on no PersistentVolumeClaim of the render")
        }),
        None => p.add(format!("{who}: no --out")),
    }
    // --server names the orchestrator's Service in each overlay.
    match r.setting("--server") {
        Some(url) => {
            for o in overlays() {
                let odocs = render(&o).unwrap();
                let deployed = check_workloads(&odocs, &mut Problems::default());
                let mut op = Problems::default();
                check_url(
                    &odocs,
                    &format!("{who} --server"),
                    &url,
                    ORCHESTRATOR,
                    false,
                    &deployed,
                    &mut op,
                );
                p.0.extend(op.0.into_iter().map(|m| format!("{m} (with {o})")));
            }
        }
        None => p.add(format!("{who}: no --server (or MESHPAD_SERVER)")),
    }
    p.finish("batch Job");
}

#[test]
fn dockerfiles_copy_what_exists_and_run_real_binaries_as_a_non_root_user() {
    let files = dockerfiles();
    assert!(!files.is_empty(), "no Dockerfile under deploy/");
    let mut p = Problems::default();
    let mut targets = BTreeSet::new();
    for path in &files {
        check_dockerfile(path, &mut p, &mut targets);
    }
    for want in ["addition", "deletion", "orchestrator", "cli"] {
        p.check(targets.contains(want), || {
            format!("no Dockerfile target {want} (found {targets:?})")
        });
    }
    p.finish("Dockerfiles");
}

#[test]
fn the_checks_catch_mistakes() {
    // The help parser sees flags, values, variables and defaults.
    let h = Help::parse(
        "Usage: x [OPTIONS]\n\nCommands:\n  batch  Do it\n  help   Print\n\nOptions:\n      --listen <LISTEN>\n          Address\n          \n          [env: MESHPAD_LISTEN=]\n          [default: 127.0.0.1:50051]\n\n      --json  Print JSON, see --other\n  -h, --help\n",
    );
    assert!(h.flags.contains("--listen") && h.flags.contains("--json") && h.flags.contains("-h"));
    assert!(
        !h.flags.contains("--other"),
        "a flag named in a description is not an option"
    );
    assert!(h.valued.contains("--listen") && !h.valued.contains("--json"));
    assert_eq!(
        h.env.get("MESHPAD_LISTEN").map(String::as_str),
        Some("--listen")
    );
    assert_eq!(
        h.defaults.get("--listen").map(String::as_str),
        Some("127.0.0.1:50051")
    );
    assert_eq!(h.commands, ["batch"]);
    // Ignore rules.
    let rules = vec![
        (true, "target".to_owned()),
        (true, "**/*.pyc".to_owned()),
        (false, "keep.pyc".to_owned()),
    ];
    assert!(ignored(&rules, "target") && ignored(&rules, "target/debug/x"));
    assert!(
        ignored(&rules, "a/b/c.pyc")
            && !ignored(&rules, "keep.pyc")
            && !ignored(&rules, "models/addition")
    );
    // Mistakes in a manifest are each found by the check that owns them.
    let docs = render("overlays/cpu").unwrap();
    let broken = |edit: &dyn Fn(&mut Value)| -> Vec<Value> {
        let mut d = (*docs).clone();
        d.iter_mut().for_each(edit);
        d
    };
    let container = |d: &mut Value, name: &str, f: &dyn Fn(&mut Value)| {
        if text(d, "/kind") == "Deployment" && text(d, "/metadata/name") == name {
            f(d.pointer_mut("/spec/template/spec/containers/0").unwrap());
        }
    };
    let args = |c: &mut Value, from: &str, to: &str| {
        for a in c["args"].as_array_mut().unwrap() {
            if a.as_str().is_some_and(|s| s.starts_with(from)) {
                *a = to.into();
            }
        }
    };
    let found = |check: fn(&[Value], &mut Problems), docs: &[Value], what: &str| {
        let mut p = Problems::default();
        check(docs, &mut p);
        assert!(
            p.0.iter().any(|m| m.contains(what)),
            "expected a problem with {what:?}, got {:#?}",
            p.0
        );
    };
    let workloads_check: fn(&[Value], &mut Problems) = |d, p| {
        check_workloads(d, p);
    };
    // Authentication and mutual TLS: a missing tenants file, a certificate outside any Secret,
    // a model service reached in plain text, a gRPC probe on a TLS port.
    found(
        check_auth,
        &broken(&|d| {
            container(d, "meshpad-orchestrator", &|c| {
                args(c, "--tenants=", "--log-format=json")
            })
        }),
        "no --tenants",
    );
    found(
        check_auth,
        &broken(&|d| {
            container(d, "meshpad-addition", &|c| {
                args(c, "--tls-cert=", "--tls-cert=/tmp/tls.crt")
            })
        }),
        "--tls-cert /tmp/tls.crt is no file of a read-only Secret volume",
    );
    found(
        check_auth,
        &broken(&|d| {
            container(d, "meshpad-orchestrator", &|c| {
                args(c, "--addition=", "--addition=http://meshpad-addition:50051")
            })
        }),
        "is not https",
    );
    found(
        workloads_check,
        &broken(&|d| {
            container(d, "meshpad-deletion", &|c| {
                c["readinessProbe"]["grpc"]["port"] = 50052.into();
            })
        }),
        "speaks TLS (--tls-cert)",
    );
    // A Dockerfile with a missing source, a root user, a flag no binary takes and a binary the
    // workspace does not build.
    let original = std::fs::read_to_string(deploy().join("docker/Dockerfile")).unwrap();
    let ignore = std::fs::read_to_string(deploy().join("docker/Dockerfile.dockerignore")).unwrap();
    for (from, to, what) in [
        (
            "COPY models/addition ",
            "COPY models/additions ",
            "COPY models/additions: no such path",
        ),
        (
            "USER 10001:10001",
            "USER root",
            "USER root is not a numeric non-root id",
        ),
        (
            "\"--models\"",
            "\"--model\"",
            "meshpad-addition takes no --model",
        ),
        (
            "/usr/local/bin/meshpad-orchestrator\"]",
            "/usr/local/bin/meshpad-orchestra\"]",
            "ENTRYPOINT /usr/local/bin/meshpad-orchestra is no [[bin]]",
        ),
        ("target/\n", "targets/\n", "does not exclude target/"),
    ] {
        let path = tmp("Dockerfile");
        let (df, ig) = if from.starts_with("target") {
            (original.clone(), ignore.replace(from, to))
        } else {
            (original.replace(from, to), ignore.clone())
        };
        assert!(
            df != original || ig != ignore,
            "{from:?} is not in the Dockerfile"
        );
        std::fs::write(&path, df).unwrap();
        std::fs::write(tmp("Dockerfile.dockerignore"), ig).unwrap();
        let mut p = Problems::default();
        check_dockerfile(&path, &mut p, &mut BTreeSet::new());
        assert!(
            p.0.iter().any(|m| m.contains(what)),
            "expected a problem with {what:?}, got {:#?}",
            p.0
        );
    }
    // Nothing wrong: nothing found.
    for check in [
        workloads_check,
        check_services,
        check_autoscaling,
        check_network,
    ] {
        let mut p = Problems::default();
        check(&docs, &mut p);
        assert!(p.0.is_empty(), "{:#?}", p.0);
    }
    let d = broken(&|d| {
        container(d, "meshpad-addition", &|c| {
            c["args"]
                .as_array_mut()
                .unwrap()
                .push("--max-batchs=4".into())
        })
    });
    found(workloads_check, &d, "takes no --max-batchs");
    let d = broken(&|d| {
        container(d, "meshpad-deletion", &|c| {
            c["readinessProbe"]["grpc"]["port"] = 50053.into()
        })
    });
    found(workloads_check, &d, "readinessProbe grpc port 50053");
    let d = broken(&|d| {
        container(d, "meshpad-deletion", &|c| {
            args(c, "--listen=", "--listen=0.0.0.0:50053")
        })
    });
    found(workloads_check, &d, "is neither --listen (50053)");
    let d = broken(&|d| {
        container(d, "meshpad-addition", &|c| {
            args(c, "--listen=", "--listen=127.0.0.1:50051")
        })
    });
    found(workloads_check, &d, "not reachable from outside the pod");
    let d = broken(&|d| {
        container(d, "meshpad-addition", &|c| {
            c["env"]
                .as_array_mut()
                .unwrap()
                .push(serde_json::json!({"name": "MESHPAD_MAX_BATCHES", "value": "4"}))
        })
    });
    found(workloads_check, &d, "sets MESHPAD_MAX_BATCHES");
    let d = broken(&|d| {
        container(d, "meshpad-addition", &|c| {
            args(c, "--drain-timeout-secs=", "--drain-timeout-secs=120")
        })
    });
    found(workloads_check, &d, "is not longer than the drain");
    let d = broken(&|d| {
        container(d, "meshpad-orchestrator", &|c| {
            args(c, "--addition=", "--addition=http://meshpad-addition:50052")
        })
    });
    found(check_services, &d, "has no port 50052");
    let d = broken(&|d| {
        container(d, "meshpad-orchestrator", &|c| {
            args(c, "--deletion=", "--deletion=http://meshpad-addition:50051")
        })
    });
    found(
        check_services,
        &d,
        "running meshpad-addition, not meshpad-deletion",
    );
    let d = broken(&|d| {
        if id(d) == "Service/meshpad-deletion" {
            d["spec"]["clusterIP"] = Value::Null;
        }
    });
    found(check_services, &d, "is not headless");
    let d = broken(&|d| {
        if id(d) == "HorizontalPodAutoscaler/meshpad-addition" {
            d["spec"]["metrics"][0]["pods"]["metric"]["name"] = "meshpad_queue_depth".into();
        }
    });
    found(
        check_autoscaling,
        &d,
        "meshpad_queue_depth is no metric the services export",
    );
    let d = broken(&|d| {
        if id(d) == "NetworkPolicy/meshpad-addition" {
            d["spec"]["ingress"][0]["from"][0] = serde_json::json!({"namespaceSelector": {}});
        }
    });
    found(check_network, &d, "not only the orchestrator's pods");
}

/// The Secret volume a file path lies in, as (Secret name, key): the path must be under a
/// read-only volumeMount of `c` whose volume is a Secret with that key (all keys, or one of its
/// `items`).
fn secret_file(w: &Workload, c: &Value, path: &str) -> Option<(String, String)> {
    let mount = list(c, "/volumeMounts").iter().find(|m| {
        let dir = text(m, "/mountPath").trim_end_matches('/');
        path.strip_prefix(dir)
            .is_some_and(|rest| rest.starts_with('/'))
    })?;
    if get(mount, "/readOnly") != &Value::Bool(true) {
        return None;
    }
    let file = path[text(mount, "/mountPath").trim_end_matches('/').len() + 1..].to_owned();
    let volume = list(w.spec(), "/volumes")
        .iter()
        .find(|v| text(v, "/name") == text(mount, "/name"))?;
    let secret = text(volume, "/secret/secretName");
    if secret.is_empty() {
        return None;
    }
    let items = list(volume, "/secret/items");
    let key = if items.is_empty() {
        file
    } else {
        text(items.iter().find(|i| text(i, "/path") == file)?, "/key").to_owned()
    };
    Some((secret.to_owned(), key))
}

/// The cert-manager Certificates of deploy/k8s/cert-manager: Secret name -> Certificate.
fn certificates() -> BTreeMap<String, Value> {
    let path = deploy().join("k8s/cert-manager/certificates.yaml");
    let yaml = std::fs::read(&path).unwrap();
    let docs = yaml_to_json(&yaml).unwrap();
    docs.as_array()
        .unwrap()
        .iter()
        .filter(|d| text(d, "/kind") == "Certificate")
        .map(|d| (text(d, "/spec/secretName").to_owned(), d.clone()))
        .collect()
}

/// The authentication and mutual-TLS wiring of an overlay: every credential a service reads is
/// a file of a mounted Secret, made by a Certificate of deploy/k8s/cert-manager where it is one;
/// the orchestrator authenticates clients and reaches the model services over https, which
/// require client certificates and probe on a plain-text health port.
fn check_auth(docs: &[Value], op: &mut Problems) {
    let certs = certificates();
    let mut model_urls = Vec::new();
    for w in workloads(docs) {
        for c in w.containers() {
            let Some(r) = run_of(&w, c, op) else {
                continue;
            };
            let who = r.who.clone();
            // Every credential the binary reads is a file of a mounted Secret.
            let secret = |flag: &str, op: &mut Problems| -> Option<(String, String)> {
                let Some(path) = r.setting(flag) else {
                    op.add(format!("{who}: no {flag}"));
                    return None;
                };
                let s = secret_file(&w, c, &path);
                op.check(s.is_some(), || {
                    format!("{who}: {flag} {path} is no file of a read-only Secret volume")
                });
                s
            };
            let model = MODEL_OF.iter().any(|(b, _)| *b == r.binary);
            if model || r.binary == ORCHESTRATOR {
                let tls = secret("--tls-cert", op);
                secret("--tls-key", op);
                // cert-manager makes the certificate; its server names include the
                // Service a client dials (the deployment's name).
                if let Some((name, _)) = &tls {
                    match certs.get(name) {
                        None => op.add(format!("{who}: Secret {name} is made by no Certificate of deploy/k8s/cert-manager")),
                        Some(cert) => op.check(
                            list(cert, "/spec/dnsNames").iter().any(|d| d == w.name()),
                            || format!("{who}: Certificate {name} has no dnsName {}", w.name()),
                        ),
                    }
                }
                secret("--tls-client-ca", op);
            }
            if model {
                op.check(r.setting("--health-listen").is_some(), || {
                    format!("{who}: requires client certificates but has no --health-listen for the probes")
                });
            }
            if r.binary == ORCHESTRATOR {
                secret("--tenants", op);
                secret("--tls-ca", op);
                let client = secret("--tls-client-cert", op);
                secret("--tls-client-key", op);
                if let Some((name, _)) = &client {
                    let usages = certs.get(name).map(|c| list(c, "/spec/usages").to_vec());
                    op.check(
                        usages.is_some_and(|u| u.iter().any(|x| x == "client auth")),
                        || format!("{who}: its client certificate ({name}) is not made for client auth"),
                    );
                }
                for flag in ["--addition", "--deletion"] {
                    let url = r.setting(flag).unwrap_or_default();
                    op.check(url.starts_with("https://"), || {
                        format!("{who}: {flag} {url} is not https: the model services require mutual TLS")
                    });
                    model_urls.push(url);
                }
            }
        }
    }
    op.check(model_urls.len() == 2, || {
        format!("the orchestrator's model service URLs: {model_urls:?}")
    });
}

#[test]
fn the_overlays_authenticate_clients_and_run_mutual_tls_between_the_services() {
    let mut p = Problems::default();
    for o in overlays() {
        let docs = render(&o).unwrap();
        let mut op = Problems::default();
        check_auth(&docs, &mut op);
        p.0.extend(op.0.into_iter().map(|m| format!("{o}: {m}")));
    }
    // The batch job authenticates too.
    let docs = render("batch").unwrap();
    let mut bp = Problems::default();
    let mut batch = 0;
    for w in workloads(&docs) {
        for c in w.containers() {
            let Some(r) = run_of(&w, c, &mut bp) else {
                continue;
            };
            if r.sub.as_deref() == Some("batch") {
                batch += 1;
                let server = r.setting("--server").unwrap_or_default();
                bp.check(server.starts_with("https://"), || {
                    format!("{}: --server {server} is not https", r.who)
                });
                let ca = r.setting("--tls-ca").unwrap_or_default();
                bp.check(secret_file(&w, c, &ca).is_some(), || {
                    format!("{}: --tls-ca {ca:?} is no file of a Secret volume", r.who)
                });
                let token = list(c, "/env")
                    .iter()
                    .find(|e| text(e, "/name") == "MESHPAD_TOKEN");
                bp.check(
                    token.is_some_and(|e| !text(e, "/valueFrom/secretKeyRef/name").is_empty()),
                    || format!("{}: no MESHPAD_TOKEN from a Secret (secretKeyRef)", r.who),
                );
            }
        }
    }
    bp.check(batch >= 1, || "no container runs meshpad batch".to_owned());
    p.0.extend(bp.0.into_iter().map(|m| format!("batch: {m}")));
    p.finish("authentication and mutual TLS");
}
