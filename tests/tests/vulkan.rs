//! The model services on the Vulkan backend (lavapipe in CI): both start on it (the deletion
//! service's start runs one deletion pass there), say which device they run on, and a
//! generation through the orchestrator gives a valid mesh, the same one twice for one seed.
//! Without a Vulkan device the test says why and passes, unless `MESHPAD_REQUIRE_VULKAN=1`.

use meshpad_api::{convert, pb};
use meshpad_e2e::{orchestrator, repo, runtime, Cluster, Flags};
use meshpad_engine::backend::vulkan;
use meshpad_sketch::{Camera, View};

fn vulkan_device() -> bool {
    match vulkan::probe(None) {
        Ok(_) => true,
        Err(e) if std::env::var("MESHPAD_REQUIRE_VULKAN").as_deref() == Ok("1") => {
            panic!("MESHPAD_REQUIRE_VULKAN=1 but no Vulkan device: {e}")
        }
        Err(e) => {
            eprintln!("skipped: no Vulkan device ({e})");
            false
        }
    }
}

#[test]
fn the_model_services_run_on_vulkan() {
    if !vulkan_device() {
        return;
    }
    let on_vulkan = || vec!["--backend".to_owned(), "vulkan".to_owned()];
    let cluster = Cluster::start(
        "vulkan",
        Flags {
            addition: on_vulkan(),
            deletion: on_vulkan(),
            ..Flags::default()
        },
    )
    .unwrap();
    for s in [&cluster.addition, &cluster.deletion] {
        let log = s.log();
        assert!(
            log.contains("running the model on Vulkan") && log.contains("subgroup_size"),
            "the service does not say it runs on Vulkan:\n{log}"
        );
    }
    let rt = runtime();
    rt.block_on(async {
        let mut c = orchestrator(&cluster.orchestrator.url).await.unwrap();
        let request = || pb::GenerateRequest {
            sketch: Some(pb::Sketch {
                png: std::fs::read(repo().join("examples/sketches/chair.png")).unwrap(),
                view: Some(convert::view(&Camera::view(View::TopFrontLeft))),
                kind: pb::SketchKind::Drawing as i32,
            }),
            sampling: Some(pb::Sampling {
                seed: 5,
                candidates: Some(1),
                // lavapipe runs the kernels on the CPU, far slower than the CPU backend.
                max_faces: Some(12),
                ..Default::default()
            }),
            output: None,
        };
        let first = c.generate(request()).await.unwrap().into_inner();
        let mesh = first.mesh.clone().unwrap();
        let nv = mesh.positions.len() / 3;
        assert!(!mesh.indices.is_empty(), "no faces");
        assert!(mesh.indices.len() / 3 <= 12, "face budget not kept");
        assert!(mesh.indices.iter().all(|&i| (i as usize) < nv));
        assert!(mesh.positions.iter().all(|p| p.is_finite()));
        let again = c.generate(request()).await.unwrap().into_inner();
        assert_eq!(again.mesh, first.mesh, "same seed, same mesh");
    });
}
