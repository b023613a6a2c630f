//! What a run measured: latencies in HDR histograms (microseconds, 3 significant digits) and
//! status counts, overall and per operation, written as a table or as JSON.

use std::collections::BTreeMap;
use std::fmt::Write as _;
use std::time::Duration;

use hdrhistogram::Histogram;
use serde_json::{json, Value};

use crate::args::Op;

/// The longest latency a histogram tells apart (longer ones are recorded as this): 1 hour.
const MAX_US: u64 = 3_600_000_000;

pub use meshpad_server::metrics::code_name;

/// Latencies and status counts of one set of requests.
#[derive(Debug, Clone)]
pub struct Stats {
    latency_us: Histogram<u64>,
    /// The OK answers alone: under overload, what admitted requests saw.
    ok_us: Histogram<u64>,
    ok: u64,
    errors: BTreeMap<&'static str, u64>,
}

impl Default for Stats {
    fn default() -> Stats {
        let h = || Histogram::new_with_bounds(1, MAX_US, 3).expect("valid histogram bounds");
        Stats {
            latency_us: h(),
            ok_us: h(),
            ok: 0,
            errors: BTreeMap::new(),
        }
    }
}

impl Stats {
    fn record(&mut self, latency: Duration, code: tonic::Code) {
        let us = u64::try_from(latency.as_micros())
            .unwrap_or(u64::MAX)
            .max(1);
        self.latency_us.saturating_record(us);
        if code == tonic::Code::Ok {
            self.ok_us.saturating_record(us);
            self.ok += 1;
        } else {
            *self.errors.entry(code_name(code)).or_default() += 1;
        }
    }

    /// Requests answered.
    pub fn requests(&self) -> u64 {
        self.latency_us.len()
    }

    /// Requests answered with an error.
    pub fn failed(&self) -> u64 {
        self.errors.values().sum()
    }

    /// The latency at `q` (0..=1) in milliseconds; `None` before any answer.
    pub fn quantile_ms(&self, q: f64) -> Option<f64> {
        (self.requests() > 0).then(|| self.latency_us.value_at_quantile(q) as f64 / 1000.0)
    }

    /// The longest latency in milliseconds; `None` before any answer.
    pub fn max_ms(&self) -> Option<f64> {
        (self.requests() > 0).then(|| self.latency_us.max() as f64 / 1000.0)
    }

    fn json(&self, duration: Duration) -> serde_json::Map<String, Value> {
        let mut m = serde_json::Map::new();
        m.insert("requests".into(), json!(self.requests()));
        m.insert("ok".into(), json!(self.ok));
        m.insert("errors".into(), json!(self.errors));
        m.insert(
            "throughput_rps".into(),
            json!(round3(rate(self.requests(), duration))),
        );
        for (name, q) in QUANTILES {
            m.insert(name.into(), json!(self.quantile_ms(q).map(round3)));
        }
        m.insert("max_ms".into(), json!(self.max_ms().map(round3)));
        let ok = (self.ok > 0).then_some(&self.ok_us);
        for (name, q) in QUANTILES {
            m.insert(
                format!("ok_{name}"),
                json!(ok.map(|h| round3(h.value_at_quantile(q) as f64 / 1000.0))),
            );
        }
        m.insert(
            "ok_max_ms".into(),
            json!(ok.map(|h| round3(h.max() as f64 / 1000.0))),
        );
        m
    }

    /// The latency of the OK answers at `q` in milliseconds; `None` before any.
    pub fn ok_quantile_ms(&self, q: f64) -> Option<f64> {
        (self.ok > 0).then(|| self.ok_us.value_at_quantile(q) as f64 / 1000.0)
    }
}

const QUANTILES: [(&str, f64); 3] = [("p50_ms", 0.50), ("p95_ms", 0.95), ("p99_ms", 0.99)];

fn rate(n: u64, d: Duration) -> f64 {
    let s = d.as_secs_f64();
    if s > 0.0 {
        n as f64 / s
    } else {
        0.0
    }
}

fn round3(v: f64) -> f64 {
    (v * 1000.0).round() / 1000.0
}

/// Everything a run recorded.
#[derive(Debug, Clone, Default)]
pub struct Recorder {
    all: Stats,
    ops: BTreeMap<Op, Stats>,
}

impl Recorder {
    /// A recorder with a row for each of `ops`, answered or not.
    pub fn new(ops: impl IntoIterator<Item = Op>) -> Recorder {
        Recorder {
            all: Stats::default(),
            ops: ops.into_iter().map(|o| (o, Stats::default())).collect(),
        }
    }

    /// One answer: its operation, its latency and its status.
    pub fn record(&mut self, op: Op, latency: Duration, code: tonic::Code) {
        self.all.record(latency, code);
        self.ops.entry(op).or_default().record(latency, code);
    }
}

/// The run's settings the report repeats.
#[derive(Debug, Clone)]
pub struct RunInfo {
    /// "open-loop" or "closed-loop".
    pub mode: &'static str,
    /// `--concurrency`.
    pub concurrency: u32,
    /// `--rate`, open-loop only.
    pub rate: Option<f64>,
    /// The address load was sent to.
    pub target: String,
    /// From the first send to the last answer (open-loop: at least the schedule's length).
    pub duration: Duration,
    /// Stopped early by Ctrl-C.
    pub interrupted: bool,
}

/// The JSON report.
pub fn json(rec: &Recorder, info: &RunInfo) -> Value {
    let mut top = rec.all.json(info.duration);
    top.insert(
        "duration_s".into(),
        json!(round3(info.duration.as_secs_f64())),
    );
    top.insert("concurrency".into(), json!(info.concurrency));
    top.insert("mode".into(), json!(info.mode));
    top.insert("rate_rps".into(), json!(info.rate));
    top.insert("target".into(), json!(info.target));
    top.insert("interrupted".into(), json!(info.interrupted));
    let ops: serde_json::Map<String, Value> = rec
        .ops
        .iter()
        .map(|(op, s)| (op.name().to_owned(), Value::Object(s.json(info.duration))))
        .collect();
    top.insert("operations".into(), Value::Object(ops));
    Value::Object(top)
}

fn ms(v: Option<f64>) -> String {
    v.map_or_else(|| "-".to_owned(), |v| format!("{v:.1}"))
}

/// The report as a table.
pub fn table(rec: &Recorder, info: &RunInfo) -> String {
    let mut out = String::new();
    let rate = info
        .rate
        .map(|r| format!(" at {r} req/s"))
        .unwrap_or_default();
    let _ = writeln!(
        out,
        "{}{rate}, concurrency {}, target {}{}",
        info.mode,
        info.concurrency,
        info.target,
        if info.interrupted {
            " (interrupted)"
        } else {
            ""
        }
    );
    let _ = writeln!(
        out,
        "{} requests in {:.2} s: {:.2} req/s",
        rec.all.requests(),
        info.duration.as_secs_f64(),
        rate_of(&rec.all, info)
    );
    let _ = writeln!(
        out,
        "\n{:<10} {:>8} {:>8} {:>8} {:>9} {:>9} {:>9} {:>9} {:>9} {:>9}",
        "operation",
        "requests",
        "ok",
        "errors",
        "req/s",
        "p50 ms",
        "p95 ms",
        "p99 ms",
        "max ms",
        "ok p99"
    );
    let rows = rec
        .ops
        .iter()
        .map(|(op, s)| (op.name(), s))
        .chain([("all", &rec.all)]);
    for (name, s) in rows {
        let _ = writeln!(
            out,
            "{:<10} {:>8} {:>8} {:>8} {:>9.2} {:>9} {:>9} {:>9} {:>9} {:>9}",
            name,
            s.requests(),
            s.ok,
            s.failed(),
            rate_of(s, info),
            ms(s.quantile_ms(0.50)),
            ms(s.quantile_ms(0.95)),
            ms(s.quantile_ms(0.99)),
            ms(s.max_ms()),
            ms(s.ok_quantile_ms(0.99)),
        );
    }
    let _ = writeln!(out, "\nstatus codes:");
    let _ = writeln!(out, "  {:<20} {:>8}", "OK", rec.all.ok);
    for (code, n) in &rec.all.errors {
        let _ = writeln!(out, "  {code:<20} {n:>8}");
    }
    let _ = write!(
        out,
        "\nlatency: every answer, errors included (ok p99: the OK answers alone){}",
        if info.rate.is_some() {
            ", from each request's scheduled send time"
        } else {
            ", from each request's send"
        }
    );
    out
}

fn rate_of(s: &Stats, info: &RunInfo) -> f64 {
    rate(s.requests(), info.duration)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn info() -> RunInfo {
        RunInfo {
            mode: "closed-loop",
            concurrency: 2,
            rate: None,
            target: "http://127.0.0.1:1".into(),
            duration: Duration::from_secs(2),
            interrupted: false,
        }
    }

    #[test]
    fn the_json_counts_and_orders_percentiles() {
        let mut r = Recorder::new([Op::Generate, Op::Edit, Op::Render]);
        for i in 1..=100u64 {
            r.record(Op::Generate, Duration::from_millis(i), tonic::Code::Ok);
        }
        r.record(
            Op::Edit,
            Duration::from_millis(5),
            tonic::Code::ResourceExhausted,
        );
        r.record(Op::Edit, Duration::from_millis(7), tonic::Code::Ok);
        let j = json(&r, &info());
        assert_eq!(j["requests"], 102);
        assert_eq!(j["ok"], 101);
        assert_eq!(j["errors"]["RESOURCE_EXHAUSTED"], 1);
        assert_eq!(j["throughput_rps"], 51.0);
        assert_eq!(j["mode"], "closed-loop");
        let g = &j["operations"]["generate"];
        assert_eq!(g["requests"], 100);
        let p = |k: &str| g[k].as_f64().unwrap();
        assert!((p("p50_ms") - 50.0).abs() < 0.1, "{g}");
        assert!((p("p99_ms") - 99.0).abs() < 0.1, "{g}");
        assert!(p("p50_ms") <= p("p95_ms") && p("p95_ms") <= p("p99_ms"));
        assert!(p("p99_ms") <= p("max_ms"));
        // The fast refusal does not pull the OK answers' percentiles down.
        let e = &j["operations"]["edit"];
        assert!((e["ok_p50_ms"].as_f64().unwrap() - 7.0).abs() < 0.01, "{e}");
        assert!(e["p50_ms"].as_f64().unwrap() < 7.0, "{e}");
        assert_eq!(j["operations"]["edit"]["errors"]["RESOURCE_EXHAUSTED"], 1);
        assert_eq!(j["operations"]["render"]["requests"], 0);
        assert!(j["operations"]["render"]["p50_ms"].is_null());
        let t = table(&r, &info());
        assert!(t.contains("RESOURCE_EXHAUSTED"), "{t}");
        assert!(t.lines().any(|l| l.starts_with("render")), "{t}");
    }
}
