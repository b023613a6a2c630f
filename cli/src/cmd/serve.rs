//! `meshpad serve`, `meshpad health` and `meshpad demo`: the three services in this process
//! on loopback (each its own gRPC server on its own port, as in a deployment), a health
//! probe, and the scripted edit loop through the public API.

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context as _;
use clap::Parser as _;
use meshpad_api::pb::orchestrator_client::OrchestratorClient;
use meshpad_api::{convert, pb};
use meshpad_pipeline::local::{default_library_path, default_models_dir};
use meshpad_pipeline::render::shaded;
use meshpad_server::{telemetry, Drain, LogFormat};
use meshpad_sketch::{edge_map, shapes, Camera, CpuRenderer, Renderer, StrokeSet, View};
use tonic_health::pb::health_check_response::ServingStatus;
use tonic_health::pb::health_client::HealthClient;
use tonic_health::pb::HealthCheckRequest;

use super::common;
use super::remote::{server_error, Remote};

/// Arguments of `meshpad serve`.
#[derive(Debug, clap::Args)]
pub struct ServeArgs {
    /// Address of the orchestrator (the model services take free loopback ports).
    #[arg(long, default_value = "127.0.0.1:50050")]
    pub listen: SocketAddr,
    #[command(flatten)]
    pub model: common::ModelArgs,
}

/// Arguments of `meshpad health`.
#[derive(Debug, clap::Args)]
pub struct HealthArgs {
    /// The orchestrator (http://HOST:PORT).
    #[arg(long, env = "MESHPAD_SERVER")]
    pub server: String,
    /// With an https:// server: the CA certificate (PEM) to verify it against.
    #[arg(long, env = "MESHPAD_TLS_CA")]
    pub tls_ca: Option<std::path::PathBuf>,
    #[command(flatten)]
    pub auth: meshpad_server::client::ClientAuthArgs,
    /// Seconds to wait for an answer.
    #[arg(long, default_value_t = 5.0)]
    pub timeout: f64,
}

/// Arguments of `meshpad demo`.
#[derive(Debug, clap::Args)]
pub struct DemoArgs {
    /// Where the meshes (GLB), the sketches sent and regenerated, the previews and the run's
    /// picture (run.png) go.
    #[arg(long, default_value = "demo")]
    pub out: PathBuf,
    #[command(flatten)]
    pub model: common::ModelArgs,
}

/// The three services running in this process.
struct Services {
    orchestrator: String,
    drains: Vec<Drain>,
    tasks: Vec<tokio::task::JoinHandle<anyhow::Result<()>>>,
}

async fn bind(addr: SocketAddr) -> anyhow::Result<(tokio::net::TcpListener, String)> {
    let l = tokio::net::TcpListener::bind(addr)
        .await
        .with_context(|| format!("binding {addr}"))?;
    let url = format!("http://{}", l.local_addr()?);
    Ok((l, url))
}

fn model_flags(model: &common::ModelArgs) -> Vec<String> {
    let mut v = vec![
        "--threads".to_owned(),
        model.threads.to_string(),
        "--backend".into(),
        model.backend.to_string(),
        "--log-format".into(),
        "text".into(),
    ];
    if let Some(m) = &model.models {
        v.extend(["--models".to_owned(), m.display().to_string()]);
    }
    v
}

async fn start(listen: SocketAddr, model: &common::ModelArgs) -> anyhow::Result<Services> {
    let loopback: SocketAddr = "127.0.0.1:0".parse()?;
    let (la, addition) = bind(loopback).await?;
    let (ld, deletion) = bind(loopback).await?;
    let (lo, orchestrator) = bind(listen).await?;
    let args = |bin: &str, more: Vec<String>| {
        std::iter::once(bin.to_owned())
            .chain(["--listen".to_owned(), "0.0.0.0:0".to_owned()])
            .chain(more)
            .collect::<Vec<_>>()
    };
    let a = meshpad_addition::Args::try_parse_from(args("meshpad-addition", model_flags(model)))?;
    let d = meshpad_deletion::Args::try_parse_from(args("meshpad-deletion", model_flags(model)))?;
    let mut orchestrator_flags: Vec<String> = vec![
        "--addition".into(),
        addition.clone(),
        "--deletion".into(),
        deletion.clone(),
        "--log-format".into(),
        "text".into(),
    ];
    // The library asked for, else the models' own, where they ship one (random test models
    // do not).
    let library = model.library.clone().unwrap_or_else(|| {
        default_library_path(&model.models.clone().unwrap_or_else(default_models_dir))
    });
    if model.library.is_some() || library.is_file() {
        orchestrator_flags.extend(["--library".to_owned(), library.display().to_string()]);
    }
    let o = meshpad_orchestrator::Args::try_parse_from(args(
        "meshpad-orchestrator",
        orchestrator_flags,
    ))?;
    let drains: Vec<Drain> = (0..3).map(|_| Drain::manual()).collect();
    let tasks = vec![
        tokio::spawn(meshpad_addition::run(a, la, drains[0].clone())),
        tokio::spawn(meshpad_deletion::run(d, ld, drains[1].clone())),
        tokio::spawn(meshpad_orchestrator::run(o, lo, drains[2].clone())),
    ];
    println!("addition {addition}");
    println!("deletion {deletion}");
    println!("orchestrator {orchestrator}");
    Ok(Services {
        orchestrator,
        drains,
        tasks,
    })
}

impl Services {
    /// Waits until the orchestrator reports SERVING (it does once both models do).
    async fn ready(&mut self) -> anyhow::Result<()> {
        let channel = meshpad_server::client::single(&self.orchestrator, None)?;
        loop {
            if let Some(t) = self
                .tasks
                .iter()
                .position(tokio::task::JoinHandle::is_finished)
            {
                let r = self.tasks.remove(t).await?;
                r?;
                anyhow::bail!("a service stopped before serving");
            }
            let mut r = tonic::Request::new(HealthCheckRequest {
                service: String::new(),
            });
            r.set_timeout(Duration::from_secs(2));
            if let Ok(s) = HealthClient::new(channel.clone()).check(r).await {
                if s.into_inner().status() == ServingStatus::Serving {
                    return Ok(());
                }
            }
            tokio::time::sleep(Duration::from_millis(200)).await;
        }
    }

    /// Drains all three (orchestrator first) and waits for them.
    async fn stop(self) -> anyhow::Result<()> {
        for d in self.drains.iter().rev() {
            d.begin();
            d.trigger();
        }
        for t in self.tasks {
            t.await??;
        }
        Ok(())
    }
}

fn runtime() -> anyhow::Result<tokio::runtime::Runtime> {
    Ok(tokio::runtime::Builder::new_multi_thread()
        .enable_all()
        .build()?)
}

/// Runs `meshpad serve`.
pub fn serve(args: ServeArgs) -> anyhow::Result<()> {
    telemetry::init("meshpad serve", LogFormat::Text, None)?;
    runtime()?.block_on(async {
        let mut s = start(args.listen, &args.model).await?;
        s.ready().await?;
        println!("ready");
        meshpad_server::shutdown_signal().await;
        s.stop().await
    })
}

/// Runs `meshpad health`.
pub fn health(args: HealthArgs) -> anyhow::Result<()> {
    let remote = Remote::connect(
        &args.server,
        args.tls_ca.as_deref(),
        &args.auth,
        meshpad_server::Priority::Interactive,
    )?;
    match remote.serving(Duration::from_secs_f64(args.timeout.max(0.1))) {
        Ok(true) => {
            println!("SERVING");
            Ok(())
        }
        Ok(false) => Err(server_error(tonic::Status::unavailable(
            "NOT_SERVING (a model service is loading, draining or unreachable)",
        ))),
        Err(s) => Err(server_error(s)),
    }
}

fn write(path: &std::path::Path, bytes: &[u8]) -> anyhow::Result<()> {
    common::write_atomic(path, bytes)
}

fn png(img: &image::RgbImage) -> anyhow::Result<Vec<u8>> {
    let mut out = std::io::Cursor::new(Vec::new());
    img.write_to(&mut out, image::ImageFormat::Png)?;
    Ok(out.into_inner())
}

/// Runs `meshpad demo`.
pub fn demo(args: DemoArgs) -> anyhow::Result<()> {
    telemetry::init_with("meshpad demo", LogFormat::Text, None, "warn")?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let loopback: SocketAddr = "127.0.0.1:0".parse()?;
    runtime()?.block_on(async {
        let t = Instant::now();
        let mut s = start(loopback, &args.model).await?;
        s.ready().await?;
        println!("services ready in {:.1} s", t.elapsed().as_secs_f64());
        let r = script(&s.orchestrator, &args.out).await;
        s.stop().await?;
        r
    })
}

/// generate -> erase -> draw through the public API, each result written to `out`.
async fn script(url: &str, out: &std::path::Path) -> anyhow::Result<()> {
    let channel = meshpad_server::client::single(url, None)?;
    let mut client = OrchestratorClient::new(channel);
    let camera = Camera::view(View::TopFrontLeft);
    let view = Some(convert::view(&camera));
    let output = Some(pb::OutputOptions {
        frame: pb::Frame::Client as i32,
        glb: true,
    });
    let sampling = |seed| {
        Some(pb::Sampling {
            seed,
            candidates: None,
            max_faces: None,
            ..Default::default()
        })
    };
    let chair = include_bytes!("../../../examples/sketches/chair.png").to_vec();
    // What each step sent: written beside its results, and its input in the run's picture.
    let mut sent: Vec<Vec<(&str, Vec<u8>)>> = vec![vec![("input", chair.clone())]];

    let t = Instant::now();
    let generated = client
        .generate(pb::GenerateRequest {
            sketch: Some(pb::Sketch {
                png: chair,
                view,
                kind: pb::SketchKind::Drawing as i32,
            }),
            sampling: sampling(0),
            output,
        })
        .await
        .map_err(server_error)?
        .into_inner();
    let mut results = vec![("1-generate", generated, t.elapsed())];

    // Erase the top of the regenerated sketch (the backrest).
    let prev = convert::edit_outcome(results[0].1.clone())?;
    let mut erased = prev.sketch.clone();
    for y in 0..50 {
        for x in 0..erased.width() {
            erased.set(i64::from(x), y, false);
        }
    }
    let to_png = |b: &meshpad_sketch::Bitmap| StrokeSet::keep_only(b.clone()).to_png();
    let t = Instant::now();
    let e1 = client
        .edit(pb::EditRequest {
            mesh: results[0].1.mesh.clone(),
            view,
            old_sketch: to_png(&prev.sketch),
            new_sketch: to_png(&erased),
            sampling: sampling(0),
            output,
            deletion_rule: None,
        })
        .await
        .map_err(server_error)?
        .into_inner();
    results.push(("2-erase", e1, t.elapsed()));
    sent.push(vec![
        ("old", to_png(&prev.sketch)),
        ("new", to_png(&erased)),
    ]);

    // Draw an armrest on the sketch the erase returned.
    let after = convert::edit_outcome(results[1].1.clone())?;
    let mut arm = (Vec::new(), Vec::new());
    shapes::push_box(
        &mut arm,
        glam_vec(0.25, 0.05, -0.3),
        glam_vec(0.3, 0.25, 0.3),
    );
    let size = after.sketch.width();
    let drawn = after.sketch.or(&edge_map(
        &CpuRenderer.render(&arm.0, &arm.1, &camera, size)?,
    ))?;
    let t = Instant::now();
    let e2 = client
        .edit(pb::EditRequest {
            mesh: results[1].1.mesh.clone(),
            view,
            old_sketch: to_png(&after.sketch),
            new_sketch: to_png(&drawn),
            sampling: sampling(1),
            output,
            deletion_rule: None,
        })
        .await
        .map_err(server_error)?
        .into_inner();
    results.push(("3-draw", e2, t.elapsed()));
    sent.push(vec![
        ("old", to_png(&after.sketch)),
        ("new", to_png(&drawn)),
    ]);

    let mut rows = Vec::new();
    for ((name, r, elapsed), sent) in results.iter().zip(&sent) {
        let o = convert::edit_outcome(r.clone())?;
        for (what, bytes) in sent {
            write(&out.join(format!("{name}-sent-{what}.png")), bytes)?;
        }
        write(&out.join(format!("{name}.glb")), &r.glb)?;
        write(&out.join(format!("{name}-sketch.png")), &o.sketch_png())?;
        let preview = shaded(&o.mesh, &camera, TILE);
        write(&out.join(format!("{name}-preview.png")), &png(&preview)?)?;
        // The sketch the step read last (an edit's new one), the result, the next sketch.
        let input = sent.last().map(|(_, b)| b.as_slice()).unwrap_or_default();
        rows.push([tile(input)?, preview, tile(&o.sketch_png())?]);
        println!(
            "{name}: {} faces ({} removed, {} added) in {:.0} ms [{}]",
            o.stats.faces,
            o.stats.faces_removed,
            o.stats.faces_added,
            elapsed.as_secs_f64() * 1000.0,
            o.timings.summary()
        );
    }
    write(&out.join("run.png"), &png(&picture(&rows))?)?;
    println!("wrote {}", out.display());
    Ok(())
}

/// Side of one picture in `run.png` and of the previews.
const TILE: u32 = 256;

/// A sketch PNG scaled to a tile (nearest, so strokes stay crisp).
fn tile(png: &[u8]) -> anyhow::Result<image::RgbImage> {
    let img = image::load_from_memory(png)
        .context("decoding a sketch")?
        .to_rgb8();
    Ok(image::imageops::resize(
        &img,
        TILE,
        TILE,
        image::imageops::FilterType::Nearest,
    ))
}

/// The whole run in one picture: a row per step (input sketch, result, next sketch) on grey.
fn picture(rows: &[[image::RgbImage; 3]]) -> image::RgbImage {
    let gap = 8;
    let n = rows.len() as u32;
    let mut img = image::RgbImage::from_pixel(
        3 * TILE + 2 * gap,
        n * TILE + n.saturating_sub(1) * gap,
        image::Rgb([200, 200, 200]),
    );
    for (r, row) in rows.iter().enumerate() {
        for (c, t) in row.iter().enumerate() {
            let (x, y) = (c as u32 * (TILE + gap), r as u32 * (TILE + gap));
            image::imageops::replace(&mut img, t, i64::from(x), i64::from(y));
        }
    }
    img
}

fn glam_vec(x: f32, y: f32, z: f32) -> meshpad_mesh::Vec3 {
    meshpad_mesh::Vec3::new(x, y, z)
}
