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
//! --requests` and `docs/measure/real-file-edits.sh` draw it). One untimed edit each way comes
//! first; with `--rounds R` the two ways take turns R times. Prints p50/p99/max and throughput
//! per concurrency level as a table and one JSON line per level and way.

use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use meshpad_api::{convert, pb};
use meshpad_e2e::{orchestrator, repo, runtime, Cluster, Flags};
use meshpad_engine::{CancelToken, CpuBackend};
use meshpad_mesh::Mesh;
use meshpad_pipeline::local::{default_models_dir, load_addition, load_deletion, load_library};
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

/// One edit, made the same way through the services and in process: request i with seed i.
struct Edit {
    mesh: Mesh,
    camera: Camera,
    old: Bitmap,
    new: Bitmap,
}

impl Edit {
    fn request(&self, seed: u64) -> pb::EditRequest {
        let png = |b: &Bitmap| StrokeSet::keep_only(b.clone()).to_png();
        pb::EditRequest {
            mesh: Some(convert::mesh_pb(&self.mesh)),
            view: Some(convert::view(&self.camera)),
            old_sketch: png(&self.old),
            new_sketch: png(&self.new),
            sampling: Some(pb::Sampling {
                seed,
                candidates: None,
                max_faces: None,
                ..Default::default()
            }),
            output: None,
            deletion_rule: None,
        }
    }

    fn in_process(&self, pipeline: &Pipeline, seed: u64) {
        let o = Options {
            seed,
            ..Options::default()
        };
        pipeline
            .edit(
                &self.mesh,
                self.camera,
                &self.old,
                &self.new,
                &o,
                &CancelToken::new(),
                &mut |_| {},
            )
            .expect("edit in process");
    }
}

fn main() -> anyhow::Result<()> {
    let n: usize = arg("--requests", "16").parse()?;
    let levels: Vec<usize> = arg("--concurrency", "1,8")
        .split(',')
        .map(str::parse)
        .collect::<Result<_, _>>()?;
    let rounds: usize = arg("--rounds", "1").parse()?;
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
    .with_library(load_library(&models, None)?);
    // The model services use every core, as the in-process pipeline does.
    let cluster = Cluster::start(
        "edit-latency",
        Flags {
            threads: Some(0),
            ..Flags::default()
        },
    )?;
    let rt = runtime();
    let url = cluster.orchestrator.url.clone();
    let edit = if which == "chair" {
        chair_edit(&rt, &url)?
    } else {
        sphere_draw(&pipeline)?
    };

    let client = rt.block_on(orchestrator(&url))?;
    // So that neither way's first-touch costs are in the figures.
    rt.block_on(client.clone().edit(edit.request(0)))?;
    edit.in_process(&pipeline, 0);
    for &c in &levels {
        // The two ways take turns, `rounds` times, so that a drift of the machine falls on both.
        let (mut services, mut local) =
            ((Vec::new(), Duration::ZERO), (Vec::new(), Duration::ZERO));
        for _ in 0..rounds.max(1) {
            let (ms, wall) = run_parallel(n, c, |i| {
                let mut client = client.clone();
                rt.block_on(client.edit(edit.request(i as u64)))
                    .expect("edit over gRPC");
            });
            services.0.extend(ms);
            services.1 += wall;
            let (ms, wall) = run_parallel(n, c, |i| edit.in_process(&pipeline, i as u64));
            local.0.extend(ms);
            local.1 += wall;
        }
        report("services", c, services.0, services.1);
        report("in-process", c, local.0, local.1);
    }
    drop(cluster);
    Ok(())
}

/// The generated chair (seed 0, through the services): the backrest erased, an armrest drawn.
fn chair_edit(rt: &tokio::runtime::Runtime, url: &str) -> anyhow::Result<Edit> {
    let camera = Camera::view(View::TopFrontLeft);
    let chair = std::fs::read(repo().join("examples/sketches/chair.png"))?;
    let g = rt
        .block_on(async {
            orchestrator(url)
                .await?
                .generate(pb::GenerateRequest {
                    sketch: Some(pb::Sketch {
                        png: chair,
                        view: Some(convert::view(&camera)),
                        kind: 0,
                    }),
                    sampling: Some(pb::Sampling {
                        seed: 0,
                        candidates: None,
                        max_faces: None,
                        ..Default::default()
                    }),
                    output: None,
                })
                .await
                .map_err(anyhow::Error::from)
        })?
        .into_inner();
    let start = convert::edit_outcome(g)?;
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
    let new = new.or(&edge_map(
        &CpuRenderer.render(&arm.0, &arm.1, &camera, size)?,
    ))?;
    Ok(Edit {
        mesh: start.mesh,
        camera,
        old,
        new,
    })
}

/// `STL/sphereWithHole.stl` in view top-front: a rectangle's outline drawn on its render.
fn sphere_draw(pipeline: &Pipeline) -> anyhow::Result<Edit> {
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
    let mut rect = Bitmap::new(size, size);
    rect.outline_rect(
        (s * 0.70) as i64,
        (s * 0.15) as i64,
        (s * 0.92) as i64,
        (s * 0.55) as i64,
    );
    let new = old.or(&rect)?;
    Ok(Edit {
        mesh,
        camera,
        old,
        new,
    })
}
