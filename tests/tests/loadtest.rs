//! `meshpad-loadtest` against the three services as processes: a closed-loop run bounded by
//! count and an open-loop run bounded by rate and duration, each through its JSON report.
//! Nothing here asserts a time: only counts and the order of the percentiles.

use std::collections::BTreeMap;
use std::process::Command;

use meshpad_e2e::{binary, Cluster, Flags};

/// The last `n` lines of `log`.
fn tail(log: &str, n: usize) -> String {
    let lines: Vec<&str> = log.lines().collect();
    lines[lines.len().saturating_sub(n)..].join("\n")
}

/// Runs the load generator with `args` against the cluster; its JSON report.
fn loadtest(c: &Cluster, args: &[&str]) -> Json {
    let out = Command::new(binary("meshpad-loadtest").unwrap())
        .args([
            "--target",
            &c.orchestrator.url,
            "--max-faces",
            "60",
            "--json",
        ])
        // Generous: a busy test machine should slow the requests, not fail them.
        .args(["--deadline-ms", "120000"])
        .args(args)
        .output()
        .expect("meshpad-loadtest runs");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        out.status.success(),
        "{args:?}: {}\n{stderr}\norchestrator log:\n{}\naddition log:\n{}",
        out.status,
        tail(&c.orchestrator.log(), 20),
        tail(&c.addition.log(), 20)
    );
    let stdout = String::from_utf8(out.stdout).unwrap();
    Json::parse(&stdout).unwrap_or_else(|e| panic!("not JSON ({e}):\n{stdout}\n{stderr}"))
}

/// `requests == ok + sum(errors)` for the whole report or one operation; the request count.
fn assert_counts_add_up(j: &Json, what: &str) -> f64 {
    let requests = j.num("requests");
    let errors: f64 = j.get("errors").obj().values().map(Json::as_f64).sum();
    assert_eq!(requests, j.num("ok") + errors, "{what}: {j:?}");
    requests
}

/// p50 <= p95 <= p99 <= max.
fn assert_percentiles_ordered(j: &Json, what: &str) {
    let q: Vec<f64> = ["p50_ms", "p95_ms", "p99_ms", "max_ms"]
        .iter()
        .map(|k| j.num(k))
        .collect();
    assert!(q.windows(2).all(|w| w[0] <= w[1]), "{what}: {q:?}");
    assert!(q[0] > 0.0, "{what}: {q:?}");
}

#[test]
fn closed_and_open_loop_runs_report_every_request() {
    let c = Cluster::start("loadtest", Flags::default()).unwrap();

    let j = loadtest(
        &c,
        &[
            "--requests",
            "6",
            "--concurrency",
            "2",
            "--mix",
            "generate=1,edit=1,render=1",
        ],
    );
    assert_eq!(j.get("mode").str(), "closed-loop");
    assert_eq!(j.num("concurrency"), 2.0);
    assert_eq!(assert_counts_add_up(&j, "closed-loop"), 6.0);
    assert!(j.num("ok") > 0.0, "{j:?}");
    assert!(j.num("throughput_rps") > 0.0 && j.num("duration_s") > 0.0);
    assert_percentiles_ordered(&j, "closed-loop");
    let ops = j.get("operations").obj();
    assert_eq!(
        ops.keys().map(String::as_str).collect::<Vec<_>>(),
        ["edit", "generate", "render"]
    );
    let mut total = 0.0;
    for (name, op) in ops {
        total += assert_counts_add_up(op, name);
        // The mix is interleaved evenly: 6 requests at 1:1:1 are 2 of each.
        assert_eq!(op.num("requests"), 2.0, "{name}: {op:?}");
        assert_percentiles_ordered(op, name);
    }
    assert_eq!(total, 6.0);

    // Open-loop: 4 requests a second for 1.5 s are 6 requests, whenever they are answered.
    let j = loadtest(
        &c,
        &[
            "--rate",
            "4",
            "--duration",
            "1.5",
            "--mix",
            "render=2,edit=1",
        ],
    );
    assert_eq!(j.get("mode").str(), "open-loop");
    assert_eq!(assert_counts_add_up(&j, "open-loop"), 6.0);
    assert!(j.num("ok") > 0.0, "{j:?}");
    assert_percentiles_ordered(&j, "open-loop");
    let ops = j.get("operations").obj();
    assert_eq!(
        ops.keys().map(String::as_str).collect::<Vec<_>>(),
        ["edit", "render"]
    );
    assert_eq!(ops["render"].num("requests"), 4.0);
    assert_eq!(ops["edit"].num("requests"), 2.0);
    for (name, op) in ops {
        assert_counts_add_up(op, name);
        assert_percentiles_ordered(op, name);
    }
}

/// Just enough JSON to read the report (this crate has no JSON library). Booleans and
/// arrays are parsed but never read.
#[allow(dead_code)]
#[derive(Debug, Clone, PartialEq)]
enum Json {
    Null,
    Bool(bool),
    Num(f64),
    Str(String),
    Arr(Vec<Json>),
    Obj(BTreeMap<String, Json>),
}

impl Json {
    fn parse(s: &str) -> Result<Json, String> {
        let mut p = Parser {
            s: s.as_bytes(),
            i: 0,
        };
        let v = p.value()?;
        p.ws();
        if p.i != p.s.len() {
            return Err(format!("trailing input at byte {}", p.i));
        }
        Ok(v)
    }

    fn get(&self, key: &str) -> &Json {
        match self {
            Json::Obj(m) => m
                .get(key)
                .unwrap_or_else(|| panic!("no {key:?} in {self:?}")),
            _ => panic!("{self:?} is not an object"),
        }
    }

    fn obj(&self) -> &BTreeMap<String, Json> {
        match self {
            Json::Obj(m) => m,
            _ => panic!("{self:?} is not an object"),
        }
    }

    fn as_f64(&self) -> f64 {
        match self {
            Json::Num(n) => *n,
            _ => panic!("{self:?} is not a number"),
        }
    }

    fn num(&self, key: &str) -> f64 {
        self.get(key).as_f64()
    }

    fn str(&self) -> &str {
        match self {
            Json::Str(s) => s,
            _ => panic!("{self:?} is not a string"),
        }
    }
}

struct Parser<'a> {
    s: &'a [u8],
    i: usize,
}

impl Parser<'_> {
    fn ws(&mut self) {
        while self.s.get(self.i).is_some_and(u8::is_ascii_whitespace) {
            self.i += 1;
        }
    }

    fn eat(&mut self, c: u8) -> Result<(), String> {
        self.ws();
        if self.s.get(self.i) == Some(&c) {
            self.i += 1;
            Ok(())
        } else {
            Err(format!("expected {:?} at byte {}", c as char, self.i))
        }
    }

    fn value(&mut self) -> Result<Json, String> {
        self.ws();
        let rest = &self.s[self.i..];
        for (word, v) in [
            ("null", Json::Null),
            ("true", Json::Bool(true)),
            ("false", Json::Bool(false)),
        ] {
            if rest.starts_with(word.as_bytes()) {
                self.i += word.len();
                return Ok(v);
            }
        }
        match rest.first() {
            Some(b'{') => {
                self.i += 1;
                let mut m = BTreeMap::new();
                self.ws();
                if self.s.get(self.i) == Some(&b'}') {
                    self.i += 1;
                    return Ok(Json::Obj(m));
                }
                loop {
                    self.ws();
                    let Json::Str(k) = self.value()? else {
                        return Err(format!("expected a key at byte {}", self.i));
                    };
                    self.eat(b':')?;
                    m.insert(k, self.value()?);
                    self.ws();
                    match self.s.get(self.i) {
                        Some(b',') => self.i += 1,
                        Some(b'}') => {
                            self.i += 1;
                            return Ok(Json::Obj(m));
                        }
                        _ => return Err(format!("expected , or }} at byte {}", self.i)),
                    }
                }
            }
            Some(b'[') => {
                self.i += 1;
                let mut v = Vec::new();
                self.ws();
                if self.s.get(self.i) == Some(&b']') {
                    self.i += 1;
                    return Ok(Json::Arr(v));
                }
                loop {
                    v.push(self.value()?);
                    self.ws();
                    match self.s.get(self.i) {
                        Some(b',') => self.i += 1,
                        Some(b']') => {
                            self.i += 1;
                            return Ok(Json::Arr(v));
                        }
                        _ => return Err(format!("expected , or ] at byte {}", self.i)),
                    }
                }
            }
            Some(b'"') => {
                // The report's strings are plain: names, codes, a URL (no escapes needed).
                let end = rest[1..]
                    .iter()
                    .position(|&c| c == b'"')
                    .ok_or("an unterminated string")?;
                let s = std::str::from_utf8(&rest[1..1 + end]).map_err(|e| e.to_string())?;
                if s.contains('\\') {
                    return Err(format!("an escape in {s:?}"));
                }
                self.i += end + 2;
                Ok(Json::Str(s.to_owned()))
            }
            Some(_) => {
                let len = rest
                    .iter()
                    .position(|c| !matches!(c, b'0'..=b'9' | b'-' | b'+' | b'.' | b'e' | b'E'))
                    .unwrap_or(rest.len());
                let n = std::str::from_utf8(&rest[..len])
                    .ok()
                    .and_then(|t| t.parse().ok())
                    .ok_or_else(|| format!("not a value at byte {}", self.i))?;
                self.i += len;
                Ok(Json::Num(n))
            }
            None => Err("unexpected end".into()),
        }
    }
}
