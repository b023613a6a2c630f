//! The three services as separate processes on loopback, driven over gRPC: every operation,
//! the kept part bit for bit, streaming, sequences, the same mesh as in process for the same
//! seed, health, metrics, request ids, and bad input answered with precise statuses while the
//! servers stay up.

use std::sync::Arc;
use std::time::Duration;

use meshpad_api::pb::addition_client::AdditionClient;
use meshpad_api::pb::deletion_client::DeletionClient;
use meshpad_api::{convert, pb, status};
use meshpad_e2e::{health, metrics, orchestrator, repo, runtime, Cluster, Flags};
use meshpad_engine::{CancelToken, CpuBackend, SamplingParams};
use meshpad_mesh::QuantizedMesh;
use meshpad_pipeline::local::{default_models_dir, load_addition, load_deletion, load_library};
use meshpad_pipeline::{input, LocalAdder, LocalDeleter, Options, Pipeline};
use meshpad_sketch::{edge_map, shapes, Bitmap, Camera, CpuRenderer, Renderer, StrokeSet, View};
use tonic::Code;
use tonic_health::pb::health_check_response::ServingStatus;
use tonic_types::StatusExt;

fn chair_png() -> Vec<u8> {
    std::fs::read(repo().join("examples/sketches/chair.png")).unwrap()
}

fn camera() -> Camera {
    Camera::view(View::TopFrontLeft)
}

/// The face budget of every generation here: the mesh a generation gives is edited next, and
/// the deletion model refuses meshes longer than its sequence (INVALID_ARGUMENT), which the
/// shipped budget allows.
const FACE_BUDGET: u32 = 200;

fn sampling(seed: u64, candidates: u32) -> Option<pb::Sampling> {
    Some(pb::Sampling {
        seed,
        candidates: Some(candidates),
        max_faces: Some(FACE_BUDGET),
        ..Default::default()
    })
}

fn png(b: &Bitmap) -> Vec<u8> {
    StrokeSet::keep_only(b.clone()).to_png()
}

/// The sketch with its top `rows` rows erased.
fn erase_top(b: &Bitmap, rows: i64) -> Bitmap {
    let mut e = b.clone();
    for y in 0..rows {
        for x in 0..i64::from(b.width()) {
            e.set(x, y, false);
        }
    }
    e
}

/// The edges of a box beside the chair (an armrest), at the sketch's size.
fn armrest(size: u32) -> Bitmap {
    let mut arm = (Vec::new(), Vec::new());
    shapes::push_box(
        &mut arm,
        meshpad_mesh::Vec3::new(0.25, 0.05, -0.3),
        meshpad_mesh::Vec3::new(0.3, 0.25, 0.3),
    );
    edge_map(&CpuRenderer.render(&arm.0, &arm.1, &camera(), size).unwrap())
}

fn faces(m: &pb::Mesh) -> Vec<[[u32; 3]; 3]> {
    let vertex = |i: u32| {
        let p = &m.positions[3 * i as usize..3 * i as usize + 3];
        [p[0].to_bits(), p[1].to_bits(), p[2].to_bits()]
    };
    m.indices
        .chunks_exact(3)
        .map(|f| [vertex(f[0]), vertex(f[1]), vertex(f[2])])
        .collect()
}

/// Every index in range, every position finite, at least one face.
fn assert_valid(m: &pb::Mesh) {
    let nv = m.positions.len() / 3;
    assert_eq!(m.positions.len() % 3, 0);
    assert_eq!(m.indices.len() % 3, 0);
    assert!(!m.indices.is_empty(), "no faces");
    assert!(
        m.indices.iter().all(|&i| (i as usize) < nv),
        "index out of range"
    );
    assert!(m.positions.iter().all(|p| p.is_finite()));
}

/// The result starts with the input's faces that were not removed, bit for bit and in order.
fn assert_kept_exactly(input: &pb::Mesh, r: &pb::EditResult) {
    let before = faces(input);
    let after = faces(r.mesh.as_ref().unwrap());
    let removed: std::collections::HashSet<u32> = r.removed_faces.iter().copied().collect();
    let kept: Vec<_> = before
        .iter()
        .enumerate()
        .filter(|(i, _)| !removed.contains(&(*i as u32)))
        .map(|(_, f)| *f)
        .collect();
    assert_eq!(r.kept_faces as usize, kept.len());
    assert_eq!(&after[..kept.len()], &kept[..], "kept faces changed");
}

fn local_pipeline() -> Pipeline {
    let models = default_models_dir();
    let be = Arc::new(CpuBackend::new(1));
    Pipeline::new(
        Arc::new(LocalDeleter::new(
            load_deletion(&models, be.clone()).unwrap(),
        )),
        Arc::new(LocalAdder::new(load_addition(&models, be).unwrap(), 32)),
    )
    .unwrap()
    .with_library(load_library(&models, None).unwrap())
}

#[test]
fn every_operation_over_grpc() {
    let cluster = Cluster::start("operations", Flags::default()).unwrap();
    let rt = runtime();
    rt.block_on(async {
        let url = &cluster.orchestrator.url;
        for (u, s) in [
            (&cluster.addition.url, "meshpad.v1.Addition"),
            (&cluster.deletion.url, "meshpad.v1.Deletion"),
            (url, "meshpad.v1.Orchestrator"),
        ] {
            assert_eq!(
                health(u, s).await.unwrap(),
                Some(ServingStatus::Serving),
                "{s}"
            );
        }
        let mut c = orchestrator(url).await.unwrap();
        let view = Some(convert::view(&camera()));
        let sketch = pb::Sketch {
            png: chair_png(),
            view,
            kind: pb::SketchKind::Drawing as i32,
        };

        // Generate, twice with one seed, and with a request id of ours.
        let mut req = tonic::Request::new(pb::GenerateRequest {
            sketch: Some(sketch.clone()),
            sampling: sampling(3, 2),
            output: Some(pb::OutputOptions {
                frame: 0,
                glb: true,
            }),
        });
        req.metadata_mut()
            .insert("x-request-id", "e2e-generate-1".parse().unwrap());
        let resp = c.generate(req).await.unwrap();
        assert_eq!(
            resp.metadata().get("x-request-id").unwrap(),
            "e2e-generate-1"
        );
        let g = resp.into_inner();
        let mesh = g.mesh.clone().unwrap();
        assert_valid(&mesh);
        assert!(g.glb.starts_with(b"glTF"));
        let stats = g.stats.unwrap();
        assert_eq!(stats.candidates, 2);
        // The model's candidate or the library's fitted item, and the result says which.
        match g.source() {
            pb::Source::Model => assert!(stats.chosen.is_some() && g.library_item.is_none()),
            pb::Source::Library => {
                let item = g.library_item.as_ref().unwrap();
                assert!(stats.chosen.is_none());
                assert!(item.path.starts_with("meshpad-corpus/train/"), "{item:?}");
                assert_eq!(item.sha256.len(), 64);
            }
            other => panic!("a generation's source is {other:?}"),
        }
        assert!(g.sketch.as_ref().unwrap().png.starts_with(b"\x89PNG"));
        let again = c
            .generate(pb::GenerateRequest {
                sketch: Some(sketch.clone()),
                sampling: sampling(3, 2),
                output: None,
            })
            .await
            .unwrap()
            .into_inner();
        assert_eq!(again.mesh, g.mesh, "same seed, same mesh");
        assert!(
            cluster.orchestrator.log().contains("e2e-generate-1"),
            "request id not logged"
        );
        assert!(
            cluster.addition.log().contains("e2e-generate-1"),
            "request id not passed on"
        );

        // The same request in process gives the same mesh.
        let local = local_pipeline();
        let strokes = input::read_nonempty_sketch(
            &chair_png(),
            Default::default(),
            local.image_size(),
            "sketch",
        )
        .unwrap();
        let opts = Options {
            seed: 3,
            candidates: Some(2),
            max_faces: Some(FACE_BUDGET as usize),
            ..Options::default()
        };
        let lo = local
            .generate(&strokes, camera(), &opts, &CancelToken::new(), &mut |_| {})
            .unwrap();
        assert_eq!(
            convert::mesh_pb(&lo.mesh),
            mesh,
            "in process and over gRPC differ"
        );

        // Delete with an explicit split: the top of the sketch red (erased).
        let old = convert::edit_outcome(g.clone()).unwrap().sketch;
        let top = old.and_not(&erase_top(&old, 50)).unwrap();
        let split = StrokeSet {
            keep: old.and_not(&top).unwrap(),
            edit: top,
        };
        let d = c
            .delete(pb::DeleteRequest {
                mesh: Some(mesh.clone()),
                sketch: Some(pb::Sketch {
                    png: split.to_png(),
                    view,
                    kind: 0,
                }),
                output: None,
                deletion_rule: None,
            })
            .await
            .unwrap()
            .into_inner();
        assert!(!d.removed_faces.is_empty(), "nothing deleted");
        assert_eq!(d.vertex_delete_prob.len(), mesh.positions.len() / 3);
        assert_kept_exactly(&mesh, &d);

        // Add with an explicit split: every input face kept, new faces after them.
        let size = old.width();
        let add = StrokeSet {
            keep: old.clone(),
            edit: armrest(size).and_not(&old).unwrap(),
        };
        let a = c
            .add(pb::AddRequest {
                mesh: Some(mesh.clone()),
                sketch: Some(pb::Sketch {
                    png: add.to_png(),
                    view,
                    kind: 0,
                }),
                sampling: sampling(1, 2),
                output: None,
            })
            .await
            .unwrap()
            .into_inner();
        assert!(a.removed_faces.is_empty());
        assert!(a.stats.unwrap().faces_added > 0, "nothing added");
        assert_kept_exactly(&mesh, &a);
        assert_valid(a.mesh.as_ref().unwrap());

        // Edit with both: erase the top, draw the armrest.
        let new = erase_top(&old, 50).or(&armrest(size)).unwrap();
        let edit_req = pb::EditRequest {
            mesh: Some(mesh.clone()),
            view,
            old_sketch: png(&old),
            new_sketch: png(&new),
            sampling: sampling(1, 2),
            output: None,
            deletion_rule: None,
        };
        let e = c.edit(edit_req.clone()).await.unwrap().into_inner();
        let es = e.stats.unwrap();
        assert!(es.faces_removed > 0 && es.faces_added > 0, "{es:?}");
        assert_kept_exactly(&mesh, &e);
        let names: Vec<&str> = e.timings.iter().map(|t| t.name.as_str()).collect();
        assert!(
            names.contains(&"diff") && names.contains(&"deletion") && names.contains(&"addition"),
            "{names:?}"
        );

        // The old sketch omitted: the mesh's own sketch is used, which is `old`.
        let mut no_old = edit_req.clone();
        no_old.old_sketch.clear();
        assert_eq!(c.edit(no_old).await.unwrap().into_inner().mesh, e.mesh);

        // An unchanged sketch changes nothing.
        let mut same = edit_req.clone();
        same.new_sketch = png(&old);
        let s = c.edit(same).await.unwrap().into_inner();
        assert_eq!(s.mesh.as_ref(), Some(&mesh));

        // RenderSketch is the sketch the generation returned.
        let r = c
            .render_sketch(pb::RenderSketchRequest {
                mesh: Some(mesh.clone()),
                view,
            })
            .await
            .unwrap()
            .into_inner();
        assert_eq!(r.png, g.sketch.as_ref().unwrap().png);

        // A sequence: generate, then the edit above; the edit's result is the single call's.
        let steps = vec![
            pb::SequenceStep {
                start: None,
                view,
                sampling: sampling(3, 2),
                output: None,
                op: Some(pb::sequence_step::Op::Generate(sketch.clone())),
                deletion_rule: None,
            },
            pb::SequenceStep {
                start: None,
                view,
                sampling: sampling(1, 2),
                output: None,
                op: Some(pb::sequence_step::Op::Edit(pb::EditSketches {
                    old_sketch: Vec::new(),
                    new_sketch: png(&new),
                })),
                deletion_rule: None,
            },
        ];
        let mut stream = c
            .apply_sequence(tokio_stream::iter(steps))
            .await
            .unwrap()
            .into_inner();
        let mut results = Vec::new();
        while let Some(r) = stream.message().await.unwrap() {
            results.push(r);
        }
        assert_eq!(results.iter().map(|r| r.index).collect::<Vec<_>>(), [0, 1]);
        assert_eq!(results[0].result.as_ref().unwrap().mesh, g.mesh);
        assert_eq!(results[1].result.as_ref().unwrap().mesh, e.mesh);

        // Streaming from the addition service: faces as they come, then the result.
        let mut addition = AdditionClient::new(
            tonic::transport::Channel::from_shared(cluster.addition.url.clone())
                .unwrap()
                .connect()
                .await
                .unwrap(),
        );
        let info = addition
            .info(pb::ModelInfoRequest {})
            .await
            .unwrap()
            .into_inner();
        let strokes = input::read_nonempty_sketch(
            &chair_png(),
            Default::default(),
            info.image_size,
            "sketch",
        )
        .unwrap();
        let req = pb::AdditionRequest {
            kept: Some(convert::grid_pb(&QuantizedMesh::empty())),
            strokes: Some(convert::planes_pb(&StrokeSet {
                keep: Bitmap::new(info.image_size, info.image_size),
                edit: strokes.all(),
            })),
            view,
            candidates: vec![
                convert::sampling_pb(&SamplingParams {
                    temperature: 0.8,
                    top_k: 8,
                    top_p: 1.0,
                    seed: 5,
                }),
                convert::sampling_pb(&SamplingParams {
                    temperature: 0.8,
                    top_k: 8,
                    top_p: 1.0,
                    seed: 6,
                }),
            ],
            use_speculator: true,
            max_faces: 40,
            min_new_tokens: 9,
            silhouette_margin_px: None,
            silhouette_faces: false,
            enough: None,
        };
        let mut events = addition.add_stream(req.clone()).await.unwrap().into_inner();
        let (mut face_events, mut progress, mut done) = (0, 0, None);
        while let Some(ev) = events.message().await.unwrap() {
            assert!(done.is_none(), "an event after the result");
            match ev.event.unwrap() {
                pb::addition_event::Event::Face(f) => {
                    assert!(f.candidate < 2);
                    assert_eq!(f.vertices.len(), 9);
                    assert!(f.vertices.iter().all(|&b| b < 128));
                    face_events += 1;
                }
                pb::addition_event::Event::Progress(_) => progress += 1,
                pb::addition_event::Event::Done(d) => done = Some(d),
            }
        }
        let done = done.expect("the stream ends with the result");
        assert_eq!(done.candidates.len(), 2);
        assert!(face_events > 0 && progress > 0);
        assert!(
            face_events <= 80,
            "{face_events} faces for a budget of 2 x 40"
        );
        let unary = addition.add(req.clone()).await.unwrap().into_inner();
        assert_eq!(
            unary.candidates, done.candidates,
            "streamed and unary differ"
        );
        // Spare seeds: four sampled, two needed. The request ends once two have finished;
        // whichever finished decoded what its seed decodes without spares.
        let mut spares = req;
        for seed in [7, 8] {
            spares
                .candidates
                .push(convert::sampling_pb(&SamplingParams {
                    temperature: 0.8,
                    top_k: 8,
                    top_p: 1.0,
                    seed,
                }));
        }
        spares.enough = Some(2);
        let sp = addition.add(spares).await.unwrap().into_inner();
        assert_eq!(sp.candidates.len(), 4);
        let finished: Vec<usize> = (0..4).filter(|&i| !sp.candidates[i].dropped).collect();
        assert!(finished.len() >= 2, "{finished:?} finished");
        for &i in &finished {
            let c = &sp.candidates[i];
            assert_ne!(c.finish, pb::FinishReason::Unspecified as i32);
            assert!(c.steps > 0);
            if let Some(u) = unary.candidates.get(i) {
                assert_eq!(c.tokens, u.tokens, "candidate {i}");
            }
        }
        for c in sp.candidates.iter().filter(|c| c.dropped) {
            assert_eq!(c.finish, pb::FinishReason::Unspecified as i32);
        }

        // Metrics in TGI's and vLLM's style; the orchestrator's carry the caller's tenant
        // (anonymous: this cluster authenticates no one) and priority.
        let m = metrics(&cluster.orchestrator.metrics).await.unwrap();
        assert!(
            m.contains(
                "meshpad_request_count{method=\"Orchestrator/Generate\",code=\"OK\",\
                 tenant=\"anonymous\",priority=\"interactive\"}"
            ),
            "{m}"
        );
        assert!(m.contains("meshpad_request_duration_seconds_bucket"), "{m}");
        let m = metrics(&cluster.addition.metrics).await.unwrap();
        for name in [
            "meshpad_time_to_first_face_seconds",
            "meshpad_time_per_output_token_seconds",
            "meshpad_generation_tokens_total",
            "meshpad_generated_faces_total",
            "meshpad_prefill_duration_seconds",
            "meshpad_decode_step_duration_seconds",
            "meshpad_batch_current_size",
            "meshpad_queue_size",
        ] {
            assert!(m.contains(name), "{name} missing from:\n{m}");
        }
    });
}

fn field(s: &tonic::Status) -> Option<String> {
    status::bad_request_field(s)
}

#[test]
fn bad_inputs_get_precise_statuses_and_the_servers_stay_up() {
    let mut cluster = Cluster::start("bad-inputs", Flags::default()).unwrap();
    let rt = runtime();
    rt.block_on(async {
        let mut c = orchestrator(&cluster.orchestrator.url).await.unwrap();
        let view = Some(convert::view(&camera()));
        let gen = |png: Vec<u8>, view: Option<pb::View>, kind: i32| pb::GenerateRequest {
            sketch: Some(pb::Sketch { png, view, kind }),
            sampling: sampling(0, 1),
            output: None,
        };
        let chair = chair_png();
        let bad_view = |az: f32, el: f32| {
            Some(pb::View {
                azimuth_deg: az,
                elevation_deg: el,
            })
        };
        // A PNG whose header claims 60000 x 60000 pixels.
        let mut bomb = chair.clone();
        bomb[16..20].copy_from_slice(&60000u32.to_be_bytes());
        bomb[20..24].copy_from_slice(&60000u32.to_be_bytes());
        let white = StrokeSet::keep_only(Bitmap::new(64, 64)).to_png();
        let cases: Vec<(&str, pb::GenerateRequest, &str)> = vec![
            (
                "azimuth out of range",
                gen(chair.clone(), bad_view(500.0, 10.0), 0),
                "sketch.view.azimuth_deg",
            ),
            (
                "NaN elevation",
                gen(chair.clone(), bad_view(0.0, f32::NAN), 0),
                "sketch.view.elevation_deg",
            ),
            ("no view", gen(chair.clone(), None, 0), "sketch.view"),
            (
                "truncated PNG",
                gen(chair[..chair.len() / 2].to_vec(), view, 0),
                "sketch.png",
            ),
            (
                "not a PNG",
                gen(b"GIF89a nonsense".to_vec(), view, 0),
                "sketch.png",
            ),
            ("PNG bomb", gen(bomb, view, 0), "sketch.png"),
            ("empty sketch", gen(white, view, 0), "sketch.png"),
            ("unknown kind", gen(chair.clone(), view, 7), "sketch.kind"),
        ];
        for (what, req, want) in cases {
            let s = c.generate(req).await.unwrap_err();
            assert_eq!(s.code(), Code::InvalidArgument, "{what}: {s:?}");
            assert_eq!(field(&s).as_deref(), Some(want), "{what}: {}", s.message());
        }
        let g = c
            .generate(gen(chair.clone(), view, 0))
            .await
            .unwrap()
            .into_inner();
        let good = g.mesh.unwrap();
        let edit = |mesh: pb::Mesh| pb::EditRequest {
            mesh: Some(mesh),
            view,
            old_sketch: Vec::new(),
            new_sketch: chair.clone(),
            sampling: sampling(0, 1),
            output: None,
            deletion_rule: None,
        };
        let mut nan = good.clone();
        nan.positions[4] = f32::NAN;
        let mut inf = good.clone();
        inf.positions[0] = f32::INFINITY;
        let mut oob = good.clone();
        oob.indices[2] = 1_000_000;
        let mut ragged = good.clone();
        ragged.indices.pop();
        let huge = pb::Mesh {
            positions: vec![0.0; 9],
            indices: [0u32, 1, 2].repeat(200_001),
        };
        for (what, mesh) in [
            ("NaN", nan),
            ("infinity", inf),
            ("index out of range", oob),
            ("ragged indices", ragged),
            ("too many faces", huge),
        ] {
            let s = c.edit(edit(mesh)).await.unwrap_err();
            assert_eq!(s.code(), Code::InvalidArgument, "{what}: {s:?}");
            assert_eq!(
                field(&s).as_deref(),
                Some("mesh"),
                "{what}: {}",
                s.message()
            );
        }
        let mut e = edit(good.clone());
        e.view = bad_view(10.0, 80.0);
        assert_eq!(
            field(&c.edit(e).await.unwrap_err()).as_deref(),
            Some("view.elevation_deg")
        );
        let mut e = edit(good.clone());
        e.new_sketch = b"\x89PNG\r\n\x1a\nbroken".to_vec();
        assert_eq!(
            field(&c.edit(e).await.unwrap_err()).as_deref(),
            Some("new_sketch")
        );
        let mut many = gen(chair.clone(), view, 0);
        many.sampling = Some(pb::Sampling {
            seed: 0,
            candidates: Some(100_000),
            max_faces: None,
            ..Default::default()
        });
        assert_eq!(
            c.generate(many).await.unwrap_err().code(),
            Code::InvalidArgument
        );
        let mut budget = gen(chair.clone(), view, 0);
        budget.sampling = Some(pb::Sampling {
            seed: 0,
            candidates: None,
            max_faces: Some(1 << 30),
            ..Default::default()
        });
        assert_eq!(
            c.generate(budget).await.unwrap_err().code(),
            Code::InvalidArgument
        );
        let imp = |data: Vec<u8>, format: &str| pb::ImportRequest {
            data,
            format: format.into(),
            view,
            frame: 0,
        };
        let s = c
            .import(imp(b"v 0 0 0\n".to_vec(), "fbx"))
            .await
            .unwrap_err();
        assert_eq!(field(&s).as_deref(), Some("format"));
        let s = c
            .import(imp(b"\x00\x01garbage".to_vec(), "glb"))
            .await
            .unwrap_err();
        assert_eq!(
            (s.code(), field(&s).as_deref()),
            (Code::InvalidArgument, Some("data"))
        );
        let s = c
            .import(imp(b"v 0 0 0\nv 1 0 0\n".to_vec(), "obj"))
            .await
            .unwrap_err();
        assert_eq!(
            (s.code(), field(&s).as_deref()),
            (Code::InvalidArgument, Some("data")),
            "no faces"
        );

        // The model services check their own inputs too.
        let channel = tonic::transport::Channel::from_shared(cluster.addition.url.clone())
            .unwrap()
            .connect()
            .await
            .unwrap();
        let mut addition = AdditionClient::new(channel);
        let q = QuantizedMesh::from_mesh(&convert::mesh(Some(&good), "mesh").unwrap());
        let mut grid = convert::grid_pb(&q);
        grid.indices.reverse();
        let size = addition
            .info(pb::ModelInfoRequest {})
            .await
            .unwrap()
            .into_inner()
            .image_size;
        let planes = convert::planes_pb(&StrokeSet {
            keep: Bitmap::new(size, size),
            edit: Bitmap::new(size, size),
        });
        let areq = pb::AdditionRequest {
            kept: Some(grid),
            strokes: Some(planes.clone()),
            view,
            candidates: vec![pb::CandidateSampling {
                seed: 0,
                temperature: 0.0,
                top_k: 0,
                top_p: 1.0,
            }],
            use_speculator: true,
            max_faces: 10,
            min_new_tokens: 0,
            silhouette_margin_px: None,
            silhouette_faces: false,
            enough: None,
        };
        let s = addition.add(areq.clone()).await.unwrap_err();
        assert_eq!(
            (s.code(), field(&s).as_deref()),
            (Code::InvalidArgument, Some("kept"))
        );
        let mut none = areq.clone();
        none.kept = None;
        none.candidates.clear();
        assert_eq!(
            field(&addition.add(none).await.unwrap_err()).as_deref(),
            Some("candidates")
        );
        let mut nan_t = areq.clone();
        nan_t.kept = None;
        nan_t.candidates[0].temperature = f32::NAN;
        assert_eq!(
            addition.add(nan_t).await.unwrap_err().code(),
            Code::InvalidArgument
        );
        let mut small = areq.clone();
        small.kept = None;
        small.strokes.as_mut().unwrap().width = 3;
        assert_eq!(
            field(&addition.add(small).await.unwrap_err()).as_deref(),
            Some("strokes")
        );
        let channel = tonic::transport::Channel::from_shared(cluster.deletion.url.clone())
            .unwrap()
            .connect()
            .await
            .unwrap();
        let mut deletion = DeletionClient::new(channel);
        let s = deletion
            .delete(pb::DeletionRequest {
                mesh: None,
                strokes: Some(planes),
                view,
                rule: None,
            })
            .await
            .unwrap_err();
        assert_eq!(
            (s.code(), field(&s).as_deref()),
            (Code::InvalidArgument, Some("mesh"))
        );
        assert!(s.get_details_bad_request().is_some());
    });
    for s in [
        &mut cluster.addition,
        &mut cluster.deletion,
        &mut cluster.orchestrator,
    ] {
        assert!(s.running(), "a service died");
    }
    cluster.wait_serving(Duration::from_secs(5)).unwrap();
}

#[test]
fn a_real_file_imported_then_edited() {
    let file = std::path::Path::new("/usr/share/assimp/models/STL/sphereWithHole.stl");
    assert!(
        file.is_file(),
        "{} is missing: install Debian's assimp-testmodels",
        file.display()
    );
    let cluster = Cluster::start("import", Flags::default()).unwrap();
    runtime().block_on(async {
        let mut c = orchestrator(&cluster.orchestrator.url).await.unwrap();
        let view = Some(convert::view(&camera()));
        let imported = c
            .import(pb::ImportRequest {
                data: std::fs::read(file).unwrap(),
                format: "sphereWithHole.stl".into(),
                view,
                frame: 0,
            })
            .await
            .unwrap()
            .into_inner();
        let mesh = imported.mesh.unwrap();
        assert_valid(&mesh);
        assert!(imported.grid_faces > 0);
        let old = convert::edit_outcome(pb::EditResult {
            mesh: Some(mesh.clone()),
            sketch: imported.sketch.clone(),
            ..Default::default()
        })
        .unwrap()
        .sketch;
        let e = c
            .edit(pb::EditRequest {
                mesh: Some(mesh.clone()),
                view,
                old_sketch: imported.sketch.unwrap().png,
                new_sketch: png(&erase_top(&old, i64::from(old.height() / 2))),
                sampling: sampling(0, 1),
                output: None,
                deletion_rule: None,
            })
            .await
            .unwrap()
            .into_inner();
        assert!(
            !e.removed_faces.is_empty(),
            "erasing half the sketch removed nothing"
        );
        assert_kept_exactly(&mesh, &e);

        // A mesh within the input limit but past what the deletion model's windows reach
        // (meshpad_engine::MAX_DELETION_WINDOWS) is the caller's problem, and says so.
        let (v, f) = shapes::uv_sphere(256, 128);
        let big = pb::Mesh {
            positions: v.iter().flat_map(|p| [p.x, p.y, p.z]).collect(),
            indices: f.iter().flatten().copied().collect(),
        };
        let s = c
            .edit(pb::EditRequest {
                mesh: Some(big),
                view,
                old_sketch: Vec::new(),
                new_sketch: png(&Bitmap::new(old.width(), old.height())),
                sampling: sampling(0, 1),
                output: None,
                deletion_rule: None,
            })
            .await
            .unwrap_err();
        assert_eq!(
            (s.code(), field(&s).as_deref()),
            (Code::InvalidArgument, Some("mesh")),
            "{s:?}"
        );
        assert!(s.message().contains("at most"), "{}", s.message());
    });
}

#[test]
fn deadlines_admission_and_drain_on_sigterm() {
    let mut cluster = Cluster::start(
        "limits",
        Flags {
            orchestrator: vec![
                "--max-concurrent".into(),
                "1".into(),
                "--max-queue".into(),
                "0".into(),
            ],
            ..Flags::default()
        },
    )
    .unwrap();
    let rt = runtime();
    let url = cluster.orchestrator.url.clone();
    let req = pb::GenerateRequest {
        sketch: Some(pb::Sketch {
            png: chair_png(),
            view: Some(convert::view(&camera())),
            kind: 0,
        }),
        sampling: sampling(0, 2),
        output: None,
    };
    rt.block_on(async {
        // A deadline shorter than the work: DEADLINE_EXCEEDED, and the addition service
        // drops the sequences of the abandoned call. The work is eight candidates with no
        // face budget to end them early (several times the deadline's worth of decoding even
        // on the fastest CPU path), so the deadline falls while they decode.
        let mut c = orchestrator(&url).await.unwrap();
        let mut long = req.clone();
        long.sampling = Some(pb::Sampling {
            seed: 0,
            candidates: Some(8),
            ..Default::default()
        });
        let mut r = tonic::Request::new(long);
        r.set_timeout(Duration::from_millis(400));
        let s = c.generate(r).await.unwrap_err();
        assert_eq!(s.code(), Code::DeadlineExceeded, "{s:?}");

        // One place, no queue: of three at once, the excess is refused with a retry delay.
        let calls: Vec<_> = (0..3)
            .map(|_| {
                let (url, req) = (url.clone(), req.clone());
                tokio::spawn(async move { orchestrator(&url).await.unwrap().generate(req).await })
            })
            .collect();
        let mut ok = 0;
        let mut refused = 0;
        for c in calls {
            match c.await.unwrap() {
                Ok(_) => ok += 1,
                Err(s) => {
                    assert_eq!(s.code(), Code::ResourceExhausted, "{s:?}");
                    assert!(status::retry_after(&s).is_some());
                    refused += 1;
                }
            }
        }
        assert!(ok >= 1 && refused >= 1, "{ok} ok, {refused} refused");
        let m = metrics(&cluster.orchestrator.metrics).await.unwrap();
        assert!(m.contains("meshpad_admission_rejections_total"), "{m}");
        assert!(m.contains("code=\"RESOURCE_EXHAUSTED\""), "{m}");
    });
    let log = cluster.addition.log();
    assert!(
        log.contains("cancelled by the caller"),
        "the abandoned call kept decoding:\n{log}"
    );

    // SIGTERM with a request in flight: it completes, then the process exits cleanly.
    let inflight = rt.spawn({
        let (url, req) = (url.clone(), req.clone());
        async move { orchestrator(&url).await.unwrap().generate(req).await }
    });
    std::thread::sleep(Duration::from_millis(500));
    cluster.orchestrator.terminate().unwrap();
    let r = rt.block_on(inflight).unwrap();
    assert!(r.is_ok(), "the in-flight request was lost: {r:?}");
    let status = cluster
        .orchestrator
        .wait_exit(Duration::from_secs(30))
        .unwrap();
    assert!(status.success(), "exit status {status}");
    let after = rt.block_on(async { orchestrator(&url).await.map(|_| ()) });
    assert!(after.is_err(), "still accepting after the drain");
}

/// The seat and backrest as a public mesh, and the sketch with the backrest's strokes erased
/// (red), split by the faces they come from.
fn seat_and_backrest() -> (pb::Mesh, StrokeSet) {
    let (v, f) = shapes::seat_and_backrest();
    let mesh = meshpad_mesh::Mesh::new(v, f).unwrap();
    let norm = mesh.normalized();
    let buffers = CpuRenderer
        .render(norm.vertices(), norm.faces(), &camera(), 128)
        .unwrap();
    let backrest: Vec<bool> = (0..mesh.faces().len()).map(|i| i >= 12).collect();
    let split = meshpad_sketch::split_strokes(&edge_map(&buffers), &buffers, &backrest);
    (convert::mesh_pb(&mesh), split)
}

#[test]
fn erasing_the_backrest_keeps_every_seat_face_over_grpc() {
    let mut cluster = Cluster::start("erase-backrest", Flags::default()).unwrap();
    runtime().block_on(async {
        let mut c = orchestrator(&cluster.orchestrator.url).await.unwrap();
        let (mesh, split) = seat_and_backrest();
        let request = |rule: Option<&str>| pb::DeleteRequest {
            mesh: Some(mesh.clone()),
            sketch: Some(pb::Sketch {
                png: split.to_png(),
                view: Some(convert::view(&camera())),
                kind: 0,
            }),
            output: None,
            deletion_rule: rule.map(str::to_owned),
        };
        // The shipped rule and the part rule by name: the backrest goes, the seat stays.
        for rule in [None, Some("part")] {
            let r = c.delete(request(rule)).await.unwrap().into_inner();
            let mut removed = r.removed_faces.clone();
            removed.sort_unstable();
            assert_eq!(removed, (12..24).collect::<Vec<u32>>(), "rule {rule:?}");
            assert_kept_exactly(&mesh, &r);
            assert_eq!(r.kept_faces, 12);
        }
        // Eq. 1 by name takes the backrest too.
        let r = c
            .delete(request(Some("vertex")))
            .await
            .unwrap()
            .into_inner();
        assert!((12..24).all(|f| r.removed_faces.contains(&f)));
        assert_kept_exactly(&mesh, &r);

        // A rule by another name: INVALID_ARGUMENT naming the field, at both services.
        let s = c.delete(request(Some("edge"))).await.unwrap_err();
        assert_eq!(
            (s.code(), field(&s).as_deref()),
            (Code::InvalidArgument, Some("deletion_rule"))
        );
        let channel = tonic::transport::Channel::from_shared(cluster.deletion.url.clone())
            .unwrap()
            .connect()
            .await
            .unwrap();
        let grid = QuantizedMesh::from_mesh(&convert::mesh(Some(&mesh), "mesh").unwrap());
        let s = DeletionClient::new(channel)
            .delete(pb::DeletionRequest {
                mesh: Some(convert::grid_pb(&grid)),
                strokes: Some(convert::planes_pb(&split)),
                view: Some(convert::view(&camera())),
                rule: Some("faces".into()),
            })
            .await
            .unwrap_err();
        assert_eq!(
            (s.code(), field(&s).as_deref()),
            (Code::InvalidArgument, Some("rule"))
        );
    });
    assert!(cluster.deletion.running() && cluster.orchestrator.running());
}
