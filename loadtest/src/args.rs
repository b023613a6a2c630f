//! The command line: flags, the request mix, and the checks that make a bad argument exit 2.

use std::fmt;
use std::str::FromStr;
use std::time::Duration;

use clap::Parser;

/// How long a run lasts when neither `--requests` nor `--duration` bounds it.
pub const DEFAULT_DURATION_S: f64 = 10.0;

/// A load generator for the MeshPad gRPC API (`meshpad.v1.Orchestrator`), loopback targets
/// only.
///
/// Closed-loop by default: `--concurrency` workers, each sending its next request when the
/// last one is answered. With `--rate` it is open-loop: requests go out on a fixed schedule
/// whatever the answers, and each latency counts from the request's scheduled send time, so
/// a slow server cannot hide its queueing (no coordinated omission). The run stops at
/// `--requests` or `--duration`, whichever comes first, and waits for the answers of the
/// requests already sent. Exit codes: 0 when the run completed (failed requests are counted,
/// not fatal), 2 for bad arguments or a target that is not a loopback address, 1 when the
/// target cannot be reached or the fixtures cannot be built through it.
#[derive(Debug, Parser)]
#[command(name = "meshpad-loadtest", version)]
pub struct Args {
    /// The orchestrator, http://HOST:PORT or https://HOST:PORT; HOST must resolve to loopback
    /// addresses only.
    #[arg(long, env = "MESHPAD_SERVER", default_value = "http://127.0.0.1:50050")]
    pub target: String,
    /// With an https:// target: the CA certificate (PEM) to verify it against (default: the
    /// system's roots), for the name in --target.
    #[arg(long, env = "MESHPAD_TLS_CA")]
    pub tls_ca: Option<std::path::PathBuf>,
    #[command(flatten)]
    pub auth: meshpad_server::client::ClientAuthArgs,
    /// The priority every request asks for: interactive or batch.
    #[arg(long, default_value = "interactive", value_parser = priority)]
    pub priority: meshpad_server::Priority,
    /// Closed-loop: the number of workers. Open-loop: the number of connections the
    /// scheduled requests are spread over (requests in flight are not capped).
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u32).range(1..=1024))]
    pub concurrency: u32,
    /// Stop sending after this many seconds (default: 10 s unless --requests is given).
    #[arg(long, value_name = "SECS", value_parser = positive_f64)]
    pub duration: Option<f64>,
    /// Stop after sending this many requests.
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    pub requests: Option<u64>,
    /// Weights of the operations, e.g. generate=1,edit=2,render=1 (an operation left out
    /// is not sent; the weights add up to at most 1000). Requests follow the weights
    /// evenly interleaved, so short runs hold the mix too.
    #[arg(long, default_value = "generate=1,edit=1,render=1")]
    pub mix: Mix,
    /// Open-loop at this many requests per second (evenly spaced); without it, closed-loop.
    #[arg(long, value_name = "RPS", value_parser = positive_f64)]
    pub rate: Option<f64>,
    /// Seed of the operation sequence and of every request's sampling seed: the same seed
    /// sends the same requests in the same order.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Sampling.max_faces of Generate and Edit: bounds the cost of each generation.
    #[arg(long, value_name = "N", default_value_t = 120, value_parser = clap::value_parser!(u32).range(1..=4096))]
    pub max_faces: u32,
    /// Sampling.candidates of Generate and Edit (default: the server's recipe).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u32).range(1..=64))]
    pub candidates: Option<u32>,
    /// The deadline of each request (grpc-timeout), in milliseconds.
    #[arg(long, value_name = "MS", default_value_t = 30_000, value_parser = clap::value_parser!(u64).range(1..))]
    pub deadline_ms: u64,
    /// Print only the JSON report on stdout (progress still goes to stderr).
    #[arg(long)]
    pub json: bool,
}

impl Args {
    /// The time bound of the run: `--duration`, or the default when `--requests` is absent.
    pub fn time_limit(&self) -> Option<Duration> {
        match (self.duration, self.requests) {
            (Some(d), _) => Some(Duration::from_secs_f64(d)),
            (None, None) => Some(Duration::from_secs_f64(DEFAULT_DURATION_S)),
            (None, Some(_)) => None,
        }
    }

    /// "open-loop" or "closed-loop".
    pub fn mode(&self) -> &'static str {
        if self.rate.is_some() {
            "open-loop"
        } else {
            "closed-loop"
        }
    }
}

fn priority(s: &str) -> Result<meshpad_server::Priority, String> {
    match s {
        "interactive" => Ok(meshpad_server::Priority::Interactive),
        "batch" => Ok(meshpad_server::Priority::Batch),
        _ => Err("interactive or batch".into()),
    }
}

fn positive_f64(s: &str) -> Result<f64, String> {
    let v: f64 = s.parse().map_err(|e| format!("{e}"))?;
    if v.is_finite() && v > 0.0 && v < 1e9 {
        Ok(v)
    } else {
        Err("must be a positive number".into())
    }
}

/// One operation of the API that the load generator sends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash)]
pub enum Op {
    /// `Generate`: a mesh from one of the bundled sketches.
    Generate,
    /// `Edit`: the fixture mesh with the top of its sketch erased.
    Edit,
    /// `RenderSketch`: the fixture mesh's sketch in some view.
    Render,
}

impl Op {
    /// Every operation, in report order.
    pub const ALL: [Op; 3] = [Op::Generate, Op::Edit, Op::Render];

    /// The name used in `--mix` and in the report.
    pub fn name(self) -> &'static str {
        match self {
            Op::Generate => "generate",
            Op::Edit => "edit",
            Op::Render => "render",
        }
    }
}

impl fmt::Display for Op {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The most the weights of a mix may add up to.
pub const MAX_TOTAL_WEIGHT: u32 = 1000;

/// Relative weights of the operations.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Mix {
    weights: [u32; 3],
}

impl Mix {
    /// The weight of `op`.
    pub fn weight(&self, op: Op) -> u32 {
        self.weights[op as usize]
    }

    /// The operations with a weight above zero.
    pub fn ops(&self) -> impl Iterator<Item = Op> + '_ {
        Op::ALL.into_iter().filter(|&o| self.weight(o) > 0)
    }

    /// One period of the operations in proportion to their weights, interleaved as evenly
    /// as they can be (smooth weighted round-robin): `generate=1,edit=2` gives edit,
    /// generate, edit. Any window of the run holds the mix's proportions, short runs too.
    pub fn sequence(&self) -> Vec<Op> {
        let total: i64 = self.weights.iter().map(|&w| i64::from(w)).sum();
        let mut current = [0i64; 3];
        (0..total)
            .map(|_| {
                for op in Op::ALL {
                    current[op as usize] += i64::from(self.weight(op));
                }
                let op = Op::ALL
                    .into_iter()
                    .filter(|&o| self.weight(o) > 0)
                    .max_by_key(|&o| (current[o as usize], std::cmp::Reverse(o as usize)))
                    .expect("a mix has an operation of weight above zero");
                current[op as usize] -= total;
                op
            })
            .collect()
    }
}

impl FromStr for Mix {
    type Err = String;

    fn from_str(s: &str) -> Result<Mix, String> {
        let mut weights = [0u32; 3];
        let mut seen = [false; 3];
        for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
            let (name, w) = part
                .split_once('=')
                .ok_or_else(|| format!("{part:?}: expected OP=WEIGHT"))?;
            let op = match name.trim().to_ascii_lowercase().as_str() {
                "generate" => Op::Generate,
                "edit" => Op::Edit,
                "render" | "render-sketch" | "rendersketch" => Op::Render,
                other => {
                    return Err(format!(
                        "unknown operation {other:?} (generate, edit or render)"
                    ))
                }
            };
            if std::mem::replace(&mut seen[op as usize], true) {
                return Err(format!("{op} is given twice"));
            }
            weights[op as usize] = w
                .trim()
                .parse::<u32>()
                .map_err(|e| format!("{part:?}: the weight is not a whole number ({e})"))?
                .min(MAX_TOTAL_WEIGHT + 1);
        }
        if weights.iter().all(|&w| w == 0) {
            return Err("no operation has a weight above zero".into());
        }
        if weights.iter().sum::<u32>() > MAX_TOTAL_WEIGHT {
            return Err(format!(
                "the weights add up to more than {MAX_TOTAL_WEIGHT}"
            ));
        }
        Ok(Mix { weights })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mix_parses_and_interleaves_by_weight() {
        let m: Mix = "generate=1, edit=2,render=0".parse().unwrap();
        assert_eq!(m.ops().collect::<Vec<_>>(), [Op::Generate, Op::Edit]);
        assert_eq!(m.sequence(), [Op::Edit, Op::Generate, Op::Edit]);
        let even: Mix = "generate=1,edit=1,render=1".parse().unwrap();
        assert_eq!(even.sequence(), [Op::Generate, Op::Edit, Op::Render]);
        let m: Mix = "generate=5,edit=3,render=2".parse().unwrap();
        let s = m.sequence();
        for op in Op::ALL {
            assert_eq!(
                s.iter().filter(|&&o| o == op).count(),
                m.weight(op) as usize
            );
        }
        let only: Mix = "render=3".parse().unwrap();
        assert_eq!(only.sequence(), [Op::Render; 3]);
    }

    #[test]
    fn bad_mixes_are_refused() {
        for bad in [
            "",
            "generate=0",
            "draw=1",
            "generate",
            "edit=x",
            "edit=-1",
            "edit=1,edit=2",
            "edit=1001",
            "edit=4294967295,render=1",
        ] {
            assert!(bad.parse::<Mix>().is_err(), "{bad:?} was accepted");
        }
    }

    #[test]
    fn time_limit_defaults_only_without_a_count() {
        let a = Args::try_parse_from(["t"]).unwrap();
        assert_eq!(
            a.time_limit(),
            Some(Duration::from_secs_f64(DEFAULT_DURATION_S))
        );
        let a = Args::try_parse_from(["t", "--requests", "5"]).unwrap();
        assert_eq!(a.time_limit(), None);
        let a = Args::try_parse_from(["t", "--requests", "5", "--duration", "2"]).unwrap();
        assert_eq!(a.time_limit(), Some(Duration::from_secs(2)));
        assert!(Args::try_parse_from(["t", "--rate", "0"]).is_err());
        assert!(Args::try_parse_from(["t", "--concurrency", "0"]).is_err());
    }
}
