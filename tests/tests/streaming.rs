//! GenerateStream and EditStream over real sockets, the three services as separate processes:
//! partial faces before the result, the result the unary call's for the same request, the
//! streamed faces placed where the result's new vertices are, bad requests refused as the
//! unary calls refuse them, and a cancelled stream freeing its work.

use std::collections::HashSet;
use std::time::Duration;

use meshpad_api::pb::orchestrator_client::OrchestratorClient;
use meshpad_api::{convert, pb, status};
use meshpad_e2e::{orchestrator, repo, runtime, Cluster, Flags};
use meshpad_sketch::{
    edge_map, shapes, Bitmap, Camera, CpuRenderer, ImageLimits, Renderer, StrokeSet, View,
};
use pb::edit_event::Event;
use tonic::transport::Channel;
use tonic::Code;

fn chair_png() -> Vec<u8> {
    std::fs::read(repo().join("examples/sketches/chair.png")).unwrap()
}

fn camera() -> Camera {
    Camera::view(View::TopFrontLeft)
}

fn sampling(seed: u64, candidates: u32) -> Option<pb::Sampling> {
    Some(pb::Sampling {
        seed,
        candidates: Some(candidates),
        max_faces: Some(200),
        ..Default::default()
    })
}

fn generate(seed: u64, candidates: u32) -> pb::GenerateRequest {
    pb::GenerateRequest {
        sketch: Some(pb::Sketch {
            png: chair_png(),
            view: Some(convert::view(&camera())),
            kind: pb::SketchKind::Drawing as i32,
        }),
        sampling: sampling(seed, candidates),
        output: None,
    }
}

/// Every event of a stream, or the status that ended it (at the call or during the stream).
async fn events(
    call: Result<tonic::Response<tonic::Streaming<pb::EditEvent>>, tonic::Status>,
) -> Result<Vec<pb::EditEvent>, tonic::Status> {
    let mut s = call?.into_inner();
    let mut out = Vec::new();
    while let Some(e) = s.message().await? {
        out.push(e);
    }
    Ok(out)
}

/// What a client shows at the end of the stream (the leading candidate and its faces, each
/// as nine float bit patterns), checking the stream's shape on the way: faces and progress
/// first, at least one faces message, the result last.
fn replay(evs: &[pb::EditEvent]) -> (u32, Vec<[u32; 9]>, pb::EditResult) {
    let (last, rest) = evs.split_last().expect("an empty stream");
    let Some(Event::Result(result)) = &last.event else {
        panic!("the last message is not the result: {last:?}");
    };
    let mut shown: Vec<[u32; 9]> = Vec::new();
    let mut leader = None;
    for e in rest {
        match &e.event {
            Some(Event::Faces(f)) => {
                assert_eq!(f.positions.len() % 9, 0);
                assert!(f.positions.iter().all(|p| p.is_finite()));
                if f.reset {
                    shown.clear();
                } else {
                    assert_eq!(
                        leader,
                        Some(f.candidate),
                        "faces of another candidate appended"
                    );
                }
                leader = Some(f.candidate);
                shown.extend(f.positions.chunks_exact(9).map(|c| {
                    let mut b = [0; 9];
                    for (b, p) in b.iter_mut().zip(c) {
                        *b = p.to_bits();
                    }
                    b
                }));
                assert_eq!(shown.len(), f.candidate_faces as usize);
            }
            Some(Event::Progress(p)) => assert!(p.faces >= shown.len() as u32),
            other => panic!("a message before the last is {other:?}"),
        }
    }
    let leader = leader.expect("no partial faces before the result");
    (leader, shown, result.clone())
}

/// The result without what is measured anew on every call.
fn untimed(mut r: pb::EditResult) -> pb::EditResult {
    r.timings.clear();
    if let Some(s) = r.stats.as_mut() {
        s.first_face_ms = None;
    }
    r
}

/// The result's faces from `from` on, each as its vertices' float bits with the vertices in
/// a canonical order (a face's winding may be rotated when the tokens are read back).
fn result_faces(m: &pb::Mesh, from: usize) -> HashSet<[[u32; 3]; 3]> {
    let v = |i: u32| {
        let p = &m.positions[3 * i as usize..3 * i as usize + 3];
        [p[0].to_bits(), p[1].to_bits(), p[2].to_bits()]
    };
    m.indices
        .chunks_exact(3)
        .skip(from)
        .map(|f| {
            let mut f = [v(f[0]), v(f[1]), v(f[2])];
            f.sort_unstable();
            f
        })
        .collect()
}

fn streamed_faces(shown: &[[u32; 9]]) -> HashSet<[[u32; 3]; 3]> {
    shown
        .iter()
        .map(|b| {
            let mut f = [[b[0], b[1], b[2]], [b[3], b[4], b[5]], [b[6], b[7], b[8]]];
            f.sort_unstable();
            f
        })
        .collect()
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

async fn client(cluster: &Cluster) -> OrchestratorClient<Channel> {
    orchestrator(&cluster.orchestrator.url).await.unwrap()
}

#[test]
fn streams_faces_then_the_unary_result_and_refuses_what_unary_refuses() {
    let cluster = Cluster::start("streaming", Flags::default()).unwrap();
    runtime().block_on(async {
        let mut c = client(&cluster).await;

        // Two candidates: the stream ends with the unary call's result.
        let evs = events(c.generate_stream(generate(3, 2)).await)
            .await
            .unwrap();
        let (_, shown, streamed) = replay(&evs);
        assert!(!shown.is_empty());
        let unary = c.generate(generate(3, 2)).await.unwrap().into_inner();
        assert_eq!(untimed(streamed), untimed(unary), "stream and unary differ");

        // One candidate, so the leader is the result: every face of the result is a streamed
        // face, bit for bit.
        let evs = events(c.generate_stream(generate(5, 1)).await)
            .await
            .unwrap();
        let (leader, shown, g) = replay(&evs);
        assert_eq!(leader, 0);
        let mesh = g.mesh.clone().unwrap();
        let got = result_faces(&mesh, 0);
        assert!(!got.is_empty());
        assert!(
            got.is_subset(&streamed_faces(&shown)),
            "a result face was not streamed where the result has it"
        );

        // An edit of that mesh moved out of the unit cube: the streamed faces are in the
        // client's frame, where the result's new faces are.
        let mut moved = mesh.clone();
        for (i, p) in moved.positions.iter_mut().enumerate() {
            *p = *p * 8.0 + [3.0, -2.0, 5.0][i % 3];
        }
        let view = Some(convert::view(&camera()));
        let old = c
            .render_sketch(pb::RenderSketchRequest {
                mesh: Some(moved.clone()),
                view,
            })
            .await
            .unwrap()
            .into_inner()
            .png;
        let size = convert::edit_outcome(g.clone()).unwrap().sketch.width();
        let old_b = StrokeSet::from_png(&old, size, &ImageLimits::default())
            .unwrap()
            .all();
        let new_b = old_b.or(&armrest(old_b.width())).unwrap();
        let edit = pb::EditRequest {
            mesh: Some(moved.clone()),
            view,
            old_sketch: old,
            new_sketch: StrokeSet::keep_only(new_b).to_png(),
            sampling: sampling(1, 1),
            output: None,
            deletion_rule: None,
        };
        let evs = events(c.edit_stream(edit.clone()).await).await.unwrap();
        let (_, shown, e) = replay(&evs);
        let unary = c.edit(edit.clone()).await.unwrap().into_inner();
        assert_eq!(
            untimed(e.clone()),
            untimed(unary),
            "stream and unary differ"
        );
        let added = result_faces(e.mesh.as_ref().unwrap(), e.kept_faces as usize);
        assert!(!added.is_empty(), "the edit added nothing");
        assert!(added.is_subset(&streamed_faces(&shown)));

        // Bad requests: the unary call's code and field, at the call or in the stream.
        let mut bad_view = generate(0, 1);
        bad_view.sketch.as_mut().unwrap().view = Some(pb::View {
            azimuth_deg: 500.0,
            elevation_deg: 10.0,
        });
        let mut nan = edit.clone();
        nan.mesh.as_mut().unwrap().positions[4] = f32::NAN;
        let mut rule = edit.clone();
        rule.deletion_rule = Some("nonsense".into());
        let mut truncated = generate(0, 1);
        let png = &mut truncated.sketch.as_mut().unwrap().png;
        png.truncate(png.len() / 2);
        for (what, s, u) in [
            (
                "azimuth",
                events(c.generate_stream(bad_view.clone()).await).await,
                c.generate(bad_view).await.map(|_| ()),
            ),
            (
                "truncated png",
                events(c.generate_stream(truncated.clone()).await).await,
                c.generate(truncated).await.map(|_| ()),
            ),
            (
                "NaN vertex",
                events(c.edit_stream(nan.clone()).await).await,
                c.edit(nan).await.map(|_| ()),
            ),
            (
                "deletion rule",
                events(c.edit_stream(rule.clone()).await).await,
                c.edit(rule).await.map(|_| ()),
            ),
        ] {
            let s = s.unwrap_err();
            let u = u.unwrap_err();
            assert_eq!(s.code(), Code::InvalidArgument, "{what}: {s:?}");
            assert_eq!((s.code(), s.message()), (u.code(), u.message()), "{what}");
            assert!(status::bad_request_field(&s).is_some(), "{what}: {s:?}");
            assert_eq!(
                status::bad_request_field(&s),
                status::bad_request_field(&u),
                "{what}"
            );
        }
    });
}

#[test]
fn a_cancelled_stream_frees_its_place_and_stops_the_decoding() {
    // One place and no queue: a second call is only admitted once the first's work is gone.
    let cluster = Cluster::start(
        "streaming-cancel",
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
    runtime().block_on(async {
        let mut c = client(&cluster).await;
        let mut s = c
            .generate_stream(generate(0, 2))
            .await
            .unwrap()
            .into_inner();
        loop {
            match s.message().await.unwrap().and_then(|e| e.event) {
                Some(Event::Faces(_)) => break,
                Some(Event::Progress(_)) => {}
                other => panic!("no partial faces before {other:?}"),
            }
        }
        // While it runs the place is taken.
        let busy = c.generate(generate(0, 1)).await.unwrap_err();
        assert_eq!(busy.code(), Code::ResourceExhausted, "{busy:?}");
        drop(s);

        // The place comes free (the RST_STREAM takes a moment to arrive; the log below shows
        // that it came free because the work was cancelled, not because it ended).
        let mut admitted = None;
        for _ in 0..100 {
            match c.generate(generate(0, 1)).await {
                Ok(r) => {
                    admitted = Some(r.into_inner());
                    break;
                }
                Err(s) if s.code() == Code::ResourceExhausted => {
                    tokio::time::sleep(Duration::from_millis(100)).await;
                }
                Err(s) => panic!("{s:?}"),
            }
        }
        assert!(admitted.is_some(), "the cancelled stream kept its place");
    });
    let log = cluster.addition.log();
    assert!(
        log.contains("cancelled by the caller"),
        "the cancelled stream kept decoding:\n{log}"
    );
}
