//! Edit latency with the services as separate processes, beside the same edits in process.
//!
//! ```sh
//! cargo build --release --workspace --bins --examples
//! target/release/examples/edit_latency --requests 16 --concurrency 1,8
//! target/release/examples/edit_latency --edit sphere-draw --requests 5 --concurrency 1
//! ```
//!
//! Each request is one Edit, request i with seed i, the same list both ways: of the generated
//! chair (erase the backrest, draw an armrest; `--edit chair`, the default), or of Debian
//! assimp-testmodels' `STL/sphereWithHole.stl` (`--edit sphere-draw`: 285 kept faces, a
//! rectangle's outline drawn on the pipeline's render in view top-front, as `meshpad bench
//! --requests` and `docs/measure/real-file-edits.sh` draw it). Prints p50/p99/max and
//! throughput per concurrency level as a table and one JSON line per level.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use meshpad_api::{convert, pb};
use meshpad_e2e::{orchestrator, repo, runtime, Cluster, Flags};
use meshpad_engine::{CancelToken, CpuBackend};
use meshpad_pipeline::local::{default_models_dir, load_addition, load_deletion, load_prior};
use meshpad_pipeline::{LocalAdder, LocalDeleter, Options, Pipeline};
use meshpad_sketch::{edge_map, shapes, Bitmap, Camera, CpuRenderer, Renderer, StrokeSet, View};

fn arg(name: &str, default: &str) -> String {
    let args: Vec<String> = std::env::args().collect();
    args.iter()
        .position(|a| a == name)
        .and_then(|i| args.get(i + 1).cloned())
        .unwrap_or_else(|| default.to_owned())
}

fn percentile(sorted: &[f64], p: f64) -> f64 {
    let i = ((sorted.len() as f64 - 1.0) * p).round() as usize;
    sorted[i.min(sorted.len() - 1)]
}

fn report(mode: &str, concurrency: usize, mut ms: Vec<f64>, wall: Duration) {
    ms.sort_by(f64::total_cmp);
    let (p50, p99, max) = (
        percentile(&ms, 0.5),
        percentile(&ms, 0.99),
        ms[ms.len() - 1],
    );
    let rps = ms.len() as f64 / wall.as_secs_f64();
    println!("{mode:<10} c={concurrency:<2} n={:<3} p50 {p50:>7.0} ms  p99 {p99:>7.0} ms  max {max:>7.0} ms  {rps:.2} edits/s", ms.len());
    println!(
        "{{\"mode\":\"{mode}\",\"concurrency\":{concurrency},\"requests\":{},\"p50_ms\":{p50:.1},\"p99_ms\":{p99:.1},\"max_ms\":{max:.1},\"throughput_rps\":{rps:.3}}}",
        ms.len()
    );
}

/// Runs `n` jobs on `concurrency` workers; each job's latency in ms.
fn run_parallel(n: usize, concurrency: usize, job: impl Fn(usize) + Sync) -> (Vec<f64>, Duration) {
    let next = AtomicUsize::new(0);
    let out = Mutex::new(Vec::with_capacity(n));
    let start = Instant::now();
    std::thread::scope(|s| {
        for _ in 0..concurrency {
            s.spawn(|| loop {
                let i = next.fetch_add(1, Ordering::SeqCst);
                if i >= n {
                    return;
                }
                let t = Instant::now();
                job(i);
                out.lock().unwrap().push(t.elapsed().as_secs_f64() * 1000.0);
            });
        }
    });
    (out.into_inner().unwrap(), start.elapsed())
}

fn main() -> anyhow::Result<()> {
    let n: usize = arg("--requests", "16").parse()?;
    let levels: Vec<usize> = arg("--concurrency", "1,8")
        .split(',')
        .map(str::parse)
        .collect::<Result<_, _>>()?;
    let which = arg("--edit", "chair");
    if which != "chair" && which != "sphere-draw" {
        anyhow::bail!("--edit is chair or sphere-draw, not {which:?}");
    }
    let models = default_models_dir();
    let be = Arc::new(CpuBackend::new(0));
    let pipeline = Pipeline::new(
        Arc::new(LocalDeleter::new(load_deletion(&models, be.clone())?)),
        Arc::new(LocalAdder::new(load_addition(&models, be)?, 32)),
    )?
    .with_prior(load_prior(&models)?);
    if which == "sphere-draw" {
        return sphere_draw(&pipeline, n, &levels);
    }
    let camera = Camera::view(View::TopFrontLeft);
    let view = Some(convert::view(&camera));
    let chair = std::fs::read(repo().join("examples/sketches/chair.png"))?;

    // The model services use every core, as the in-process pipeline below does.
    let cluster = Cluster::start(
        "edit-latency",
        Flags {
            threads: Some(0),
            ..Flags::default()
        },
    )?;
    let rt = runtime();
    let url = cluster.orchestrator.url.clone();
    let g = rt
        .block_on(async {
            orchestrator(&url)
                .await?
                .generate(pb::GenerateRequest {
                    sketch: Some(pb::Sketch {
                        png: chair,
                        view,
                        kind: 0,
                    }),
                    sampling: Some(pb::Sampling {
                        seed: 0,
                        candidates: None,
                        max_faces: None,
                    }),
                    output: None,
                })
                .await
                .map_err(anyhow::Error::from)
        })?
        .into_inner();
    let start = convert::edit_outcome(g.clone())?;
    let old = start.sketch.clone();
    let size = old.width();
    let mut new = old.clone();
    for y in 0..50 {
        for x in 0..i64::from(size) {
            new.set(x, y, false);
        }
    }
    let mut arm = (Vec::new(), Vec::new());
    shapes::push_box(
        &mut arm,
        meshpad_mesh::Vec3::new(0.25, 0.05, -0.3),
        meshpad_mesh::Vec3::new(0.3, 0.25, 0.3),
    );
    let new: Bitmap = new.or(&edge_map(
        &CpuRenderer.render(&arm.0, &arm.1, &camera, size)?,
    ))?;
    let png = |b: &Bitmap| StrokeSet::keep_only(b.clone()).to_png();
    let request = |seed: u64| pb::EditRequest {
        mesh: g.mesh.clone(),
        view,
        old_sketch: png(&old),
        new_sketch: png(&new),
        sampling: Some(pb::Sampling {
            seed,
            candidates: None,
            max_faces: None,
        }),
        output: None,
        deletion_rule: None,
    };

    for &c in &levels {
        let client = rt.block_on(orchestrator(&url))?;
        let (ms, wall) = run_parallel(n, c, |i| {
            let mut client = client.clone();
            rt.block_on(client.edit(request(i as u64)))
                .expect("edit over gRPC");
        });
        report("services", c, ms, wall);
    }
    drop(cluster);

    for &c in &levels {
        let (ms, wall) = run_parallel(n, c, |i| {
            let o = Options {
                seed: i as u64,
                ..Options::default()
            };
            pipeline
                .edit(
                    &start.mesh,
                    camera,
                    &old,
                    &new,
                    &o,
                    &CancelToken::new(),
                    &mut |_| {},
                )
                .expect("edit in process");
        });
        report("in-process", c, ms, wall);
    }
    Ok(())
}

/// The draw on `STL/sphereWithHole.stl`: through the services, then in process.
fn sphere_draw(pipeline: &Pipeline, n: usize, levels: &[usize]) -> anyhow::Result<()> {
    let dir = std::env::var_os("MESHPAD_ASSIMP_MODELS")
        .map(std::path::PathBuf::from)
        .unwrap_or_else(|| "/usr/share/assimp/models".into());
    let file = dir.join("STL/sphereWithHole.stl");
    let bytes = std::fs::read(&file).map_err(|e| {
        anyhow::anyhow!(
            "{}: {e} (apt-get install assimp-testmodels)",
            file.display()
        )
    })?;
    let mesh =
        meshpad_pipeline::input::mesh_from_file(&bytes, meshpad_mesh::io::Format::Stl, "mesh")?;
    let camera = Camera::view(View::TopFront);
    let size = pipeline.image_size();
    let old = pipeline.render_sketch(&mesh, camera)?;
    let s = f64::from(size);
    let (x0, x1) = ((s * 0.70) as i64, (s * 0.92) as i64);
    let (y0, y1) = ((s * 0.15) as i64, (s * 0.55) as i64);
    let mut rect = Bitmap::new(size, size);
    for x in x0..=x1 {
        rect.set(x, y0, true);
        rect.set(x, y1, true);
    }
    for y in y0..=y1 {
        rect.set(x0, y, true);
        rect.set(x1, y, true);
    }
    let new = old.or(&rect)?;
    let png = |b: &Bitmap| StrokeSet::keep_only(b.clone()).to_png();
    let view = Some(convert::view(&camera));
    let request = |seed: u64| pb::EditRequest {
        mesh: Some(convert::mesh_pb(&mesh)),
        view,
        old_sketch: png(&old),
        new_sketch: png(&new),
        sampling: Some(pb::Sampling {
            seed,
            candidates: None,
            max_faces: None,
        }),
        output: None,
        deletion_rule: None,
    };
    let cluster = Cluster::start(
        "edit-latency-sphere",
        Flags {
            threads: Some(0),
            ..Flags::default()
        },
    )?;
    let rt = runtime();
    let url = cluster.orchestrator.url.clone();
    for &c in levels {
        let client = rt.block_on(orchestrator(&url))?;
        // One call first so the services' first-touch costs are not in the figures.
        rt.block_on(client.clone().edit(request(0)))?;
        let (ms, wall) = run_parallel(n, c, |i| {
            let mut client = client.clone();
            rt.block_on(client.edit(request(i as u64)))
                .expect("edit over gRPC");
        });
        report("services", c, ms, wall);
    }
    drop(cluster);
    for &c in levels {
        let edit = |seed: u64| {
            let o = Options {
                seed,
                ..Options::default()
            };
            pipeline
                .edit(
                    &mesh,
                    camera,
                    &old,
                    &new,
                    &o,
                    &CancelToken::new(),
                    &mut |_| {},
                )
                .expect("edit in process")
        };
        edit(0);
        let (ms, wall) = run_parallel(n, c, |i| {
            edit(i as u64);
        });
        report("in-process", c, ms, wall);
    }
    Ok(())
}
