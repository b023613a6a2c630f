//! Reliability: the three services as separate processes under overload, faults, shutdown,
//! a batch job killed half-way, and hostile input. Every wait is bounded; no assertion reads
//! the clock, only the order and the statuses of what came back.

use std::collections::{BTreeMap, BTreeSet};
use std::os::unix::fs::MetadataExt as _;
use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::Arc;
use std::time::{Duration, Instant};

use meshpad_api::{convert, pb};
use meshpad_e2e::{binary, metric_sum, metrics, orchestrator, repo, runtime, Cluster, Flags};
use meshpad_sketch::{Bitmap, Camera, View};
use rand::{RngExt as _, SeedableRng as _};
use tonic::Code;

fn example(name: &str) -> Vec<u8> {
    std::fs::read(repo().join("examples/sketches").join(name)).unwrap()
}

fn view() -> Option<pb::View> {
    Some(convert::view(&Camera::view(View::TopFrontLeft)))
}

fn generate(png: Vec<u8>, seed: u64, max_faces: u32) -> pb::GenerateRequest {
    pb::GenerateRequest {
        sketch: Some(pb::Sketch {
            png,
            view: view(),
            kind: pb::SketchKind::Drawing as i32,
        }),
        sampling: Some(pb::Sampling {
            seed,
            candidates: Some(1),
            max_faces: Some(max_faces),
            ..Default::default()
        }),
        output: None,
    }
}

fn with_timeout<T>(msg: T, t: Duration) -> tonic::Request<T> {
    let mut r = tonic::Request::new(msg);
    r.set_timeout(t);
    r
}

/// A sketch PNG: `keep` in black and `edit` in red on white.
fn split_png(keep: &Bitmap, edit: &Bitmap) -> Vec<u8> {
    let mut img = image::RgbImage::from_pixel(keep.width(), keep.height(), image::Rgb([255; 3]));
    for (x, y, p) in img.enumerate_pixels_mut() {
        let (xi, yi) = (i64::from(x), i64::from(y));
        if edit.get(xi, yi) {
            *p = image::Rgb([255, 0, 0]);
        } else if keep.get(xi, yi) {
            *p = image::Rgb([0, 0, 0]);
        }
    }
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png).unwrap();
    out.into_inner()
}

/// The sketch split at row `rows`: above it erased, below it kept.
fn split_at(b: &Bitmap, rows: u32) -> (Bitmap, Bitmap) {
    let (mut keep, mut edit) = (b.clone(), b.clone());
    for y in 0..b.height() {
        for x in 0..b.width() {
            let (xi, yi) = (i64::from(x), i64::from(y));
            if y < rows {
                keep.set(xi, yi, false);
            } else {
                edit.set(xi, yi, false);
            }
        }
    }
    (keep, edit)
}

fn codes<'a, T: 'a>(
    results: impl IntoIterator<Item = &'a Result<T, tonic::Status>>,
) -> BTreeMap<String, usize> {
    let mut m = BTreeMap::new();
    for r in results {
        let k = match r {
            Ok(_) => "OK".to_owned(),
            Err(s) => format!("{:?}", s.code()),
        };
        *m.entry(k).or_default() += 1;
    }
    m
}

/// Waits until `f` holds, polling; false if it never did within `limit`.
async fn eventually<F, Fut>(limit: Duration, mut f: F) -> bool
where
    F: FnMut() -> Fut,
    Fut: std::future::Future<Output = bool>,
{
    let end = Instant::now() + limit;
    while Instant::now() < end {
        if f().await {
            return true;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    false
}

#[test]
fn overload_refuses_the_excess_at_once_and_memory_stays_bounded() {
    // Two running and two waiting at the front door; everything past that is refused.
    let cluster = Cluster::start(
        "overload",
        Flags {
            orchestrator: ["--max-concurrent", "2", "--max-queue", "2"]
                .map(String::from)
                .to_vec(),
            ..Flags::default()
        },
    )
    .unwrap();
    let rt = runtime();
    let url = cluster.orchestrator.url.clone();
    let wave = |clients: usize| {
        let url = url.clone();
        rt.block_on(async move {
            let start = Arc::new(tokio::sync::Barrier::new(clients));
            let tasks: Vec<_> = (0..clients)
                .map(|i| {
                    let (url, start) = (url.clone(), start.clone());
                    tokio::spawn(async move {
                        let mut c = orchestrator(&url).await.unwrap();
                        start.wait().await;
                        let r = c
                            .generate(generate(example("chair.png"), i as u64, 40))
                            .await;
                        (r, Instant::now())
                    })
                })
                .collect();
            let mut out = Vec::new();
            for t in tasks {
                out.push(t.await.unwrap());
            }
            out
        })
    };
    let peaks =
        |c: &Cluster| [&c.addition, &c.deletion, &c.orchestrator].map(|s| s.peak_rss().unwrap());

    let first = wave(12);
    let tally = codes(first.iter().map(|(r, _)| r));
    let refused = tally.get("ResourceExhausted").copied().unwrap_or(0);
    let ok = tally.get("OK").copied().unwrap_or(0);
    assert_eq!(ok + refused, 12, "only OK or RESOURCE_EXHAUSTED: {tally:?}");
    assert!(refused >= 8, "at most 4 admitted of 12 at once: {tally:?}");
    // Refusals come at once: every one is back before the first admitted request is done.
    let first_ok = first
        .iter()
        .filter(|(r, _)| r.is_ok())
        .map(|(_, t)| *t)
        .min()
        .unwrap();
    for (r, t) in &first {
        if let Err(s) = r {
            assert!(*t < first_ok, "a refusal waited for admitted work: {s:?}");
            assert!(meshpad_api::status::retry_after(s).is_some(), "{s:?}");
        }
    }
    let after_first = peaks(&cluster);

    // Nearly three times the clients: the same work is admitted, so the same memory is used.
    let second = wave(32);
    let tally = codes(second.iter().map(|(r, _)| r));
    let ok = tally.get("OK").copied().unwrap_or(0);
    let refused = tally.get("ResourceExhausted").copied().unwrap_or(0);
    assert_eq!(ok + refused, 32, "{tally:?}");
    assert!(ok >= 1 && refused >= 28, "{tally:?}");
    let after_second = peaks(&cluster);
    for ((name, a), b) in ["addition", "deletion", "orchestrator"]
        .iter()
        .zip(after_first)
        .zip(after_second)
    {
        eprintln!("{name}: peak RSS {} MiB then {} MiB", a >> 20, b >> 20);
        assert!(
            b <= a + (a / 4).max(64 << 20),
            "{name}'s peak memory grew with the refused clients: {a} -> {b} bytes"
        );
    }
    let m = rt.block_on(metrics(&cluster.orchestrator.metrics)).unwrap();
    assert!(
        metric_sum(&m, "meshpad_admission_rejections_total") >= 36.0,
        "{m}"
    );
}

#[test]
fn addition_killed_mid_stream_then_back_gives_the_same_mesh() {
    let mut cluster = Cluster::start("kill-addition", Flags::default()).unwrap();
    let rt = runtime();
    let url = cluster.orchestrator.url.clone();
    let chair = || {
        rt.block_on(async {
            orchestrator(&url)
                .await
                .unwrap()
                .generate(generate(example("chair.png"), 7, 120))
                .await
        })
        .unwrap()
        .into_inner()
    };
    let reference = chair();

    // Generations in flight; the addition service dies once it is decoding them.
    let inflight: Vec<_> = ["table.png", "house.png", "chair.png", "table.png"]
        .into_iter()
        .enumerate()
        .map(|(i, sketch)| {
            let url = url.clone();
            rt.spawn(async move {
                let mut c = orchestrator(&url).await.unwrap();
                c.generate(with_timeout(
                    generate(example(sketch), 20 + i as u64, 1500),
                    Duration::from_secs(120),
                ))
                .await
            })
        })
        .collect();
    let addition_metrics = cluster.addition.metrics.clone();
    let decoding = rt.block_on(eventually(Duration::from_secs(60), || {
        let a = addition_metrics.clone();
        async move {
            metrics(&a)
                .await
                .map(|m| metric_sum(&m, "meshpad_requests_running") >= 2.0)
                .unwrap_or(false)
        }
    }));
    assert!(decoding, "the requests never reached the addition service");
    cluster.addition.kill();
    let results: Vec<_> = inflight
        .into_iter()
        .map(|t| rt.block_on(t).unwrap())
        .collect();
    let tally = codes(&results);
    // What finished before the kill is fine; the rest is told the service is gone, before
    // its deadline (a hang would end in DEADLINE_EXCEEDED).
    let lost = tally.get("Unavailable").copied().unwrap_or(0);
    assert!(lost >= 1, "nothing was in flight at the kill: {tally:?}");
    assert_eq!(lost + tally.get("OK").copied().unwrap_or(0), 4, "{tally:?}");

    // The orchestrator stays up, reports its dependency down, and recovers with it.
    assert!(cluster.orchestrator.running());
    let o = url.clone();
    let down = rt.block_on(eventually(Duration::from_secs(30), || {
        let o = o.clone();
        async move {
            meshpad_e2e::health(&o, "").await.ok().flatten()
                != Some(tonic_health::pb::health_check_response::ServingStatus::Serving)
        }
    }));
    assert!(down, "health still SERVING with the addition service gone");
    cluster.addition.restart().unwrap();
    cluster.wait_serving(Duration::from_secs(120)).unwrap();
    let again = chair();
    let (a, b) = (reference.mesh.unwrap(), again.mesh.unwrap());
    assert_eq!(a.positions, b.positions, "same seed, different mesh");
    assert_eq!(a.indices, b.indices, "same seed, different mesh");
}

#[test]
fn a_slow_deletion_service_meets_deadlines_and_recovers() {
    let cluster = Cluster::start(
        "slow-deletion",
        Flags {
            slow_deletion: true,
            ..Flags::default()
        },
    )
    .unwrap();
    let link = cluster.deletion_link.as_ref().unwrap();
    let rt = runtime();
    let url = cluster.orchestrator.url.clone();
    rt.block_on(async {
        let mut c = orchestrator(&url).await.unwrap();
        let made = c
            .generate(generate(example("chair.png"), 1, 120))
            .await
            .unwrap()
            .into_inner();
        let outcome = convert::edit_outcome(made.clone()).unwrap();
        let (keep, edit) = split_at(&outcome.sketch, 50);
        let delete = pb::DeleteRequest {
            mesh: made.mesh.clone(),
            sketch: Some(pb::Sketch {
                png: split_png(&keep, &edit),
                view: view(),
                kind: pb::SketchKind::Drawing as i32,
            }),
            output: None,
            deletion_rule: None,
        };
        let fast = c.delete(delete.clone()).await.unwrap().into_inner();

        link.set_delay(Duration::from_secs(3));
        let late = c
            .delete(with_timeout(delete.clone(), Duration::from_millis(1500)))
            .await
            .unwrap_err();
        assert_eq!(late.code(), Code::DeadlineExceeded, "{late:?}");
        let edit_req = pb::EditRequest {
            mesh: made.mesh.clone(),
            view: view(),
            old_sketch: split_png(&outcome.sketch, &Bitmap::new(keep.width(), keep.height())),
            new_sketch: split_png(&keep, &Bitmap::new(keep.width(), keep.height())),
            sampling: Some(pb::Sampling {
                seed: 0,
                candidates: Some(1),
                max_faces: Some(40),
                ..Default::default()
            }),
            output: None,
            deletion_rule: None,
        };
        let late = c
            .edit(with_timeout(edit_req, Duration::from_millis(1500)))
            .await
            .unwrap_err();
        assert_eq!(late.code(), Code::DeadlineExceeded, "{late:?}");
        // Given the time, the slow service's answer is the same answer.
        let slow = c
            .delete(with_timeout(delete.clone(), Duration::from_secs(60)))
            .await
            .unwrap()
            .into_inner();
        assert_eq!(slow.removed_faces, fast.removed_faces);
        assert_eq!(slow.mesh, fast.mesh);

        link.set_delay(Duration::ZERO);
        let back = c.delete(delete).await.unwrap().into_inner();
        assert_eq!(back.mesh, fast.mesh);
    });
    let m = rt.block_on(metrics(&cluster.orchestrator.metrics)).unwrap();
    assert!(m.contains("code=\"DEADLINE_EXCEEDED\""), "{m}");
}

/// `n` generations in flight at once on the orchestrator, each with its own seed.
fn load(rt: &tokio::runtime::Runtime, url: &str, n: usize) -> Vec<tokio::task::JoinHandle<bool>> {
    (0..n)
        .map(|i| {
            let url = url.to_owned();
            rt.spawn(async move {
                let mut c = orchestrator(&url).await.unwrap();
                let r = c
                    .generate(generate(example("house.png"), 100 + i as u64, 120))
                    .await;
                if let Err(s) = &r {
                    eprintln!("request {i}: {s:?}");
                }
                r.is_ok()
            })
        })
        .collect()
}

#[test]
fn sigterm_under_load_loses_no_admitted_request() {
    let mut cluster = Cluster::start("drain-under-load", Flags::default()).unwrap();
    let rt = runtime();
    let url = cluster.orchestrator.url.clone();
    let running = |addr: String, n: f64| {
        rt.block_on(eventually(Duration::from_secs(60), || {
            let a = addr.clone();
            async move {
                metrics(&a)
                    .await
                    .map(|m| metric_sum(&m, "meshpad_requests_running") >= n)
                    .unwrap_or(false)
            }
        }))
    };

    // The model service drains: what it admitted finishes, then it exits cleanly.
    let calls = load(&rt, &url, 6);
    assert!(running(cluster.addition.metrics.clone(), 6.0));
    cluster.addition.terminate().unwrap();
    let ok = calls
        .into_iter()
        .map(|c| rt.block_on(c).unwrap())
        .filter(|ok| *ok)
        .count();
    assert_eq!(
        ok, 6,
        "admitted requests lost in the addition service's drain"
    );
    let status = cluster.addition.wait_exit(Duration::from_secs(60)).unwrap();
    assert!(status.success(), "addition exit status {status}");

    // The orchestrator drains the same way once the model service is back.
    cluster.addition.restart().unwrap();
    cluster.wait_serving(Duration::from_secs(120)).unwrap();
    let calls = load(&rt, &url, 6);
    assert!(running(cluster.orchestrator.metrics.clone(), 6.0));
    cluster.orchestrator.terminate().unwrap();
    let ok = calls
        .into_iter()
        .map(|c| rt.block_on(c).unwrap())
        .filter(|ok| *ok)
        .count();
    assert_eq!(ok, 6, "admitted requests lost in the orchestrator's drain");
    let status = cluster
        .orchestrator
        .wait_exit(Duration::from_secs(60))
        .unwrap();
    assert!(status.success(), "orchestrator exit status {status}");
}

/// A batch working directory: the example sketches and a manifest of `lines`.
fn batch_dir(name: &str, lines: &[String]) -> PathBuf {
    let dir = repo().join("target/tmp/e2e").join(name);
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    for s in ["chair.png", "table.png", "house.png"] {
        std::fs::write(dir.join(s), example(s)).unwrap();
    }
    std::fs::write(dir.join("manifest.jsonl"), lines.join("\n")).unwrap();
    dir
}

fn sequence_line(id: &str, first: &str, second: &str, seed: u64) -> String {
    format!(
        r#"{{"id": "{id}", "view": "top-front-left", "steps": [{{"op": "generate", "sketch": "{first}", "seed": {seed}, "max_faces": 40}}, {{"op": "generate", "sketch": "{second}", "seed": {seed}, "max_faces": 40}}]}}"#
    )
}

fn batch(dir: &Path, server: &str, extra: &[&str]) -> Command {
    let mut c = Command::new(binary("meshpad").unwrap());
    c.arg("batch")
        .arg(dir.join("manifest.jsonl"))
        .args(["--server", server, "--out"])
        .arg(dir.join("out"))
        .args(extra)
        .env_remove("JOB_COMPLETION_INDEX")
        .env_remove("MESHPAD_SHARD")
        .env_remove("MESHPAD_SHARDS");
    c
}

fn summary(dir: &Path, name: &str) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("out").join(name)).unwrap()).unwrap()
}

fn done_ids(dir: &Path) -> BTreeMap<String, u64> {
    std::fs::read_dir(dir.join("out"))
        .unwrap()
        .flatten()
        .filter(|e| e.path().is_dir() && !e.file_name().to_string_lossy().starts_with('.'))
        .map(|e| {
            let ino = std::fs::metadata(e.path().join("summary.json"))
                .unwrap()
                .ino();
            (e.file_name().to_string_lossy().into_owned(), ino)
        })
        .collect()
}

#[test]
fn a_batch_killed_half_way_resumes_without_redoing_or_losing_a_sequence() {
    let cluster = Cluster::start("batch", Flags::default()).unwrap();
    let url = cluster.orchestrator.url.clone();
    let sketches = ["chair.png", "table.png", "house.png"];
    let lines: Vec<String> = (0..6)
        .map(|i| {
            sequence_line(
                &format!("s{i}"),
                sketches[i % 3],
                sketches[(i + 1) % 3],
                i as u64,
            )
        })
        .collect();
    let dir = batch_dir("batch-resume", &lines);

    let mut first = batch(&dir, &url, &["--concurrency", "1"]).spawn().unwrap();
    let end = Instant::now() + Duration::from_secs(300);
    while !dir.join("out").is_dir() || done_ids(&dir).len() < 2 {
        assert!(
            Instant::now() < end,
            "the batch never finished two sequences"
        );
        assert!(first.try_wait().unwrap().is_none(), "the batch ended early");
        std::thread::sleep(Duration::from_millis(50));
    }
    first.kill().unwrap();
    first.wait().unwrap();
    let before = done_ids(&dir);
    assert!(before.len() < 6, "the batch finished before it was killed");

    let out = batch(&dir, &url, &["--concurrency", "2"]).output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = summary(&dir, "batch-0-of-1.json");
    assert_eq!(s["skipped"], before.len(), "{s}");
    assert_eq!(s["done"], 6 - before.len(), "{s}");
    assert_eq!(s["failed"].as_array().unwrap().len(), 0, "{s}");
    let after = done_ids(&dir);
    assert_eq!(
        after.keys().cloned().collect::<BTreeSet<_>>(),
        (0..6).map(|i| format!("s{i}")).collect::<BTreeSet<_>>()
    );
    for (id, ino) in &before {
        assert_eq!(after[id], *ino, "{id} was redone");
    }
    for id in after.keys() {
        let seq = dir.join("out").join(id);
        let steps: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(seq.join("summary.json")).unwrap())
                .unwrap();
        assert_eq!(steps["steps"].as_array().unwrap().len(), 2, "{id}");
        for f in ["step-00.glb", "step-01.glb", "step-01-sketch.png"] {
            assert!(seq.join(f).is_file(), "{id} lacks {f}");
        }
    }
    let partial: Vec<_> = std::fs::read_dir(dir.join("out/.partial"))
        .unwrap()
        .collect();
    assert!(partial.is_empty(), "{partial:?} left half-done");

    // Another shard's share of a finished run: all of it already done, nothing redone.
    let out = batch(&dir, &url, &["--shard", "1/2"]).output().unwrap();
    assert!(out.status.success());
    let s = summary(&dir, "batch-1-of-2.json");
    assert_eq!(
        (s["sequences"].as_u64(), s["skipped"].as_u64()),
        (Some(3), Some(3))
    );

    // Bad input: the good sequences are done, the bad one named, exit 2 for the Job.
    let mut lines = vec![sequence_line("good", "chair.png", "table.png", 1)];
    lines.push(sequence_line("missing", "chair.png", "nowhere.png", 2));
    let dir = batch_dir("batch-bad", &lines);
    let out = batch(&dir, &url, &[]).output().unwrap();
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    let s = summary(&dir, "batch-0-of-1.json");
    assert_eq!(s["done"], 1, "{s}");
    assert_eq!(s["failed"][0]["id"], "missing", "{s}");
    assert!(dir.join("out/good/summary.json").is_file());
    let dir = batch_dir(
        "batch-malformed",
        &[lines[0].clone(), "{\"id\": \"x\"".into()],
    );
    let out = batch(&dir, &url, &[]).output().unwrap();
    assert_eq!(out.status.code(), Some(2), "{out:?}");
    assert!(String::from_utf8_lossy(&out.stderr).contains("line 2"));
    assert!(
        !dir.join("out/good").exists(),
        "work started on a malformed manifest"
    );
}

#[test]
fn every_assimp_test_model_through_import() {
    let root = Path::new("/usr/share/assimp/models");
    assert!(
        root.is_dir(),
        "{} missing: install the Debian package assimp-testmodels",
        root.display()
    );
    let mut files = Vec::new();
    let mut stack = vec![root.to_owned()];
    while let Some(d) = stack.pop() {
        for e in std::fs::read_dir(&d).unwrap().flatten() {
            let p = e.path();
            if p.is_dir() {
                stack.push(p);
            } else {
                files.push(p);
            }
        }
    }
    files.sort();
    assert!(files.len() > 100, "{} files", files.len());
    let mut cluster = Cluster::start("import-all", Flags::default()).unwrap();
    let rt = runtime();
    let url = cluster.orchestrator.url.clone();
    let mut tally: BTreeMap<String, usize> = BTreeMap::new();
    rt.block_on(async {
        let mut c = orchestrator(&url).await.unwrap();
        for f in &files {
            let format = f
                .extension()
                .map(|e| e.to_string_lossy().into_owned())
                .unwrap_or_default();
            let r = c
                .import(pb::ImportRequest {
                    data: std::fs::read(f).unwrap(),
                    format,
                    view: view(),
                    frame: 0,
                })
                .await;
            match &r {
                Ok(ok) => {
                    let m = ok.get_ref().mesh.as_ref().unwrap();
                    assert!(m.positions.iter().all(|v| v.is_finite()), "{}", f.display());
                    let n = (m.positions.len() / 3) as u32;
                    assert!(m.indices.iter().all(|i| *i < n), "{}", f.display());
                    assert!(!ok.get_ref().sketch.as_ref().unwrap().png.is_empty());
                }
                Err(s) => assert_eq!(s.code(), Code::InvalidArgument, "{}: {s:?}", f.display()),
            }
            *tally
                .entry(codes([&r]).into_keys().next().unwrap())
                .or_default() += 1;
        }
    });
    eprintln!("{} files: {tally:?}", files.len());
    assert!(tally.get("OK").copied().unwrap_or(0) >= 20, "{tally:?}");
    assert!(cluster.orchestrator.running(), "the orchestrator died");
    cluster.wait_serving(Duration::from_secs(10)).unwrap();
}

/// A PNG whose header claims 60000 x 60000 pixels over a few bytes of data.
fn png_bomb() -> Vec<u8> {
    fn chunk(out: &mut Vec<u8>, kind: &[u8; 4], data: &[u8]) {
        out.extend((data.len() as u32).to_be_bytes());
        let start = out.len();
        out.extend(kind);
        out.extend(data);
        let crc = crc32fast::hash(&out[start..]);
        out.extend(crc.to_be_bytes());
    }
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    let mut ihdr = Vec::new();
    ihdr.extend(60000u32.to_be_bytes());
    ihdr.extend(60000u32.to_be_bytes());
    ihdr.extend([8, 2, 0, 0, 0]);
    chunk(&mut out, b"IHDR", &ihdr);
    chunk(
        &mut out,
        b"IDAT",
        &[0x78, 0x9c, 0xed, 0xc1, 0x01, 0x0d, 0x00, 0x00],
    );
    chunk(&mut out, b"IEND", &[]);
    out
}

#[test]
fn fuzzed_request_fields_get_precise_statuses_and_no_process_dies() {
    let mut cluster = Cluster::start("fuzz", Flags::default()).unwrap();
    let rt = runtime();
    let url = cluster.orchestrator.url.clone();
    let mut rng = rand::rngs::StdRng::seed_from_u64(0x5eed);
    let chair = example("chair.png");
    let (mesh, sketch) = rt.block_on(async {
        let r = orchestrator(&url)
            .await
            .unwrap()
            .generate(generate(chair.clone(), 0, 60))
            .await
            .unwrap()
            .into_inner();
        (r.mesh.unwrap(), r.sketch.unwrap().png)
    });
    let bomb = png_bomb();
    let blank = split_png(&Bitmap::new(256, 256), &Bitmap::new(256, 256));
    let floats = [
        f32::NAN,
        f32::INFINITY,
        f32::NEG_INFINITY,
        1e30,
        -1e30,
        720.0,
        -95.0,
    ];
    let mut tally: BTreeMap<String, usize> = BTreeMap::new();
    for case in 0..80 {
        let mut png = match rng.random_range(0..6) {
            0 => chair.clone(),
            1 => chair[..rng.random_range(0..chair.len())].to_vec(),
            2 => bomb.clone(),
            3 => blank.clone(),
            4 => Vec::new(),
            _ => (0..rng.random_range(1..4096))
                .map(|_| rng.random())
                .collect(),
        };
        if rng.random_bool(0.1) {
            png = sketch.clone();
        }
        let mut v = view().unwrap();
        if rng.random_bool(0.5) {
            let f = floats[rng.random_range(0..floats.len())];
            if rng.random_bool(0.5) {
                v.azimuth_deg = f;
            } else {
                v.elevation_deg = f;
            }
        }
        let mut m = mesh.clone();
        match rng.random_range(0..6) {
            0 => {
                let i = rng.random_range(0..m.positions.len());
                m.positions[i] = floats[rng.random_range(0..3)];
            }
            1 => {
                let i = rng.random_range(0..m.indices.len());
                m.indices[i] = u32::MAX - rng.random_range(0..3);
            }
            2 => {
                m.positions.pop();
            }
            3 => m.indices.truncate(m.indices.len() - 1),
            4 => m.indices = vec![0; 3 * 2_000_000],
            _ => {}
        }
        let sampling = Some(pb::Sampling {
            seed: rng.random(),
            candidates: [Some(0), Some(1), Some(65), Some(u32::MAX)][rng.random_range(0..4)],
            max_faces: [Some(0), Some(30), Some(5000), Some(u32::MAX)][rng.random_range(0..4)],
            // Unknown enum values (4, 99) read as unspecified.
            sources: [0, 1, 2, 3, 4, 99][rng.random_range(0..6)],
        });
        let kind = [0, 1, 7][rng.random_range(0..3)];
        let s = pb::Sketch {
            png: png.clone(),
            view: Some(v),
            kind,
        };
        let deadline = Duration::from_secs(120);
        let r: Result<(), tonic::Status> = rt.block_on(async {
            let mut c = orchestrator(&url).await.unwrap();
            match case % 5 {
                0 => c
                    .generate(with_timeout(
                        pb::GenerateRequest {
                            sketch: Some(s),
                            sampling,
                            output: None,
                        },
                        deadline,
                    ))
                    .await
                    .map(drop),
                1 => c
                    .edit(with_timeout(
                        pb::EditRequest {
                            mesh: Some(m),
                            view: Some(v),
                            old_sketch: sketch.clone(),
                            new_sketch: png,
                            sampling,
                            output: None,
                            deletion_rule: None,
                        },
                        deadline,
                    ))
                    .await
                    .map(drop),
                2 => c
                    .delete(with_timeout(
                        pb::DeleteRequest {
                            mesh: Some(m),
                            sketch: Some(s),
                            output: None,
                            deletion_rule: None,
                        },
                        deadline,
                    ))
                    .await
                    .map(drop),
                3 => c
                    .render_sketch(pb::RenderSketchRequest {
                        mesh: Some(m),
                        view: Some(v),
                    })
                    .await
                    .map(drop),
                _ => c
                    .import(pb::ImportRequest {
                        data: png,
                        format: ["obj", "ply", "stl", "off", "glb", "gltf", "png"]
                            [rng.random_range(0..7)]
                        .into(),
                        view: Some(v),
                        frame: rng.random_range(0..4),
                    })
                    .await
                    .map(drop),
            }
        });
        if let Err(s) = &r {
            assert_eq!(s.code(), Code::InvalidArgument, "case {case}: {s:?}");
            assert!(!s.message().is_empty(), "case {case}: no message");
        }
        *tally
            .entry(codes([&r]).into_keys().next().unwrap())
            .or_default() += 1;
    }
    eprintln!("80 fuzzed requests: {tally:?}");
    assert!(
        tally.get("InvalidArgument").copied().unwrap_or(0) >= 40,
        "{tally:?}"
    );
    for s in [
        &mut cluster.addition,
        &mut cluster.deletion,
        &mut cluster.orchestrator,
    ] {
        assert!(s.running(), "a service died:\n{}", s.log());
    }
    cluster.wait_serving(Duration::from_secs(10)).unwrap();
}
