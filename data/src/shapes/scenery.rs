//! Buildings and scenery: house, tower, tree.

use glam::{Affine3A, Vec2, Vec3};

use super::primitives::{at, at_rot_y, side_frame, v2, v3, MeshBuilder};
use super::sampler::Sampler;

/// The roof of a house part.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Roof {
    Gable,
    Hip,
    Pyramid,
    Flat,
    Shed,
    Gambrel,
}

/// Builds a roof over the wall block `[-w/2, w/2] x [-d/2, d/2]` centred at `c` (the wall top's
/// centre); the ridge runs along X. Returns the ridge height above the wall top.
fn roof(s: &mut Sampler, b: &mut MeshBuilder, kind: Roof, c: Vec3, w: f32, d: f32) -> f32 {
    let o = s.f(0.1, 0.5);
    let (hx, hz) = (w * 0.5 + o, d * 0.5 + o);
    let rh = d * s.f(0.3, 0.55);
    match kind {
        Roof::Gable => {
            let tri = [v2(-hz, -0.05), v2(hz, -0.05), v2(0.0, rh)];
            if s.flag(0.4, "eaved_gable") {
                // A thin roof slab (inverted V) over a gable infill.
                let t = s.f(0.12, 0.25);
                let v = [
                    v2(-hz, -0.05),
                    v2(0.0, rh),
                    v2(hz, -0.05),
                    v2(hz, -0.05 - t),
                    v2(0.0, rh - t * 1.4),
                    v2(-hz, -0.05 - t),
                ];
                b.prism(at(c) * side_frame(0.0), &v, 2.0 * hx);
                let infill = [
                    v2(-d * 0.5, 0.0),
                    v2(d * 0.5, 0.0),
                    v2(0.0, rh - t * 1.4 - o * rh / hz),
                ];
                b.prism(at(c) * side_frame(0.0), &infill, w);
            } else {
                b.prism(at(c) * side_frame(0.0), &tri, 2.0 * hx);
            }
        }
        Roof::Hip | Roof::Pyramid => {
            let ridge = if kind == Roof::Pyramid {
                0.0
            } else {
                ((hx - hz) * s.f(0.6, 1.0)).max(hx * 0.2)
            };
            let mut pts = vec![
                v3(-hx, 0.0, -hz),
                v3(hx, 0.0, -hz),
                v3(hx, 0.0, hz),
                v3(-hx, 0.0, hz),
            ];
            if ridge > 0.0 {
                pts.extend([v3(-ridge, rh, 0.0), v3(ridge, rh, 0.0)]);
                let faces: [&[usize]; 5] = [
                    &[0, 1, 2, 3],
                    &[0, 1, 5, 4],
                    &[3, 2, 5, 4],
                    &[0, 3, 4],
                    &[1, 2, 5],
                ];
                b.convex_polytope_dyn(at(c), &pts, faces.into_iter());
            } else {
                pts.push(v3(0.0, rh, 0.0));
                let faces: [&[usize]; 5] = [
                    &[0, 1, 2, 3],
                    &[0, 1, 4],
                    &[1, 2, 4],
                    &[2, 3, 4],
                    &[3, 0, 4],
                ];
                b.convex_polytope_dyn(at(c), &pts, faces.into_iter());
            }
        }
        Roof::Flat => {
            let t = s.f(0.15, 0.3);
            b.block(c + v3(-hx, 0.0, -hz), c + v3(hx, t, hz));
            if s.flag(0.5, "parapet") {
                let p = 0.15;
                let ph = s.f(0.3, 0.6);
                b.block(c + v3(-hx, t, hz - p), c + v3(hx, t + ph, hz));
                b.block(c + v3(-hx, t, -hz), c + v3(hx, t + ph, -hz + p));
                b.block(c + v3(-hx, t, -hz + p), c + v3(-hx + p, t + ph, hz - p));
                b.block(c + v3(hx - p, t, -hz + p), c + v3(hx, t + ph, hz - p));
                return t + ph;
            }
            return t;
        }
        Roof::Shed => {
            let low = rh * 0.35;
            let poly = [v2(-hz, -0.05), v2(hz, -0.05), v2(hz, low), v2(-hz, rh)];
            b.prism(at(c) * side_frame(0.0), &poly, 2.0 * hx);
        }
        Roof::Gambrel => {
            let poly = [
                v2(-hz, -0.05),
                v2(hz, -0.05),
                v2(hz * 0.62, rh * 0.62),
                v2(0.0, rh),
                v2(-hz * 0.62, rh * 0.62),
            ];
            b.prism(at(c) * side_frame(0.0), &poly, 2.0 * hx);
        }
    }
    rh
}

fn pick_roof(s: &mut Sampler) -> Roof {
    let (roof, tag) = [
        (Roof::Gable, "gable_roof"),
        (Roof::Gable, "gable_roof"),
        (Roof::Hip, "hip_roof"),
        (Roof::Pyramid, "pyramid_roof"),
        (Roof::Flat, "flat_roof"),
        (Roof::Shed, "shed_roof"),
        (Roof::Gambrel, "gambrel_roof"),
    ][s.int(0, 6) as usize];
    s.tag(tag);
    roof
}

/// Houses. Front door towards +Z.
pub(crate) fn house(s: &mut Sampler, b: &mut MeshBuilder) {
    let w = s.f(5.0, 10.0);
    let d = s.f(4.0, 8.0).min(w * 0.95);
    let hw = w * s.key(0.3, 0.85);
    let (hx, hz) = (w * 0.5, d * 0.5);
    let found = if s.flag(0.3, "foundation") {
        let f = s.f(0.2, 0.5);
        b.block(v3(-hx - 0.15, 0.0, -hz - 0.15), v3(hx + 0.15, f, hz + 0.15));
        f
    } else {
        0.0
    };
    let top = found + hw;
    b.block(v3(-hx, found, -hz), v3(hx, top, hz));
    let kind = pick_roof(s);
    let rh = roof(s, b, kind, v3(0.0, top, 0.0), w, d);
    if s.flag(0.3, "side_wing") {
        // An L-shaped plan: a lower wing at the back of one side, with its own roof.
        let ww = w * s.f(0.35, 0.5);
        let wd = d * s.f(0.6, 0.9);
        let wh = hw * s.f(0.6, 0.95);
        let side = if s.chance(0.5) { -1.0 } else { 1.0 };
        let cx = side * (hx + ww * 0.5 - 0.01);
        let cz = -hz + wd * 0.5;
        b.block(
            v3(cx - ww * 0.5, found, cz - wd * 0.5),
            v3(cx + ww * 0.5, found + wh, cz + wd * 0.5),
        );
        let wing_roof = if kind == Roof::Flat {
            Roof::Flat
        } else {
            Roof::Shed
        };
        roof(s, b, wing_roof, v3(cx, found + wh, cz), ww, wd);
    }
    if kind != Roof::Flat && s.flag(0.5, "chimney") {
        let cx = hx * s.f(-0.6, 0.6);
        let cz = hz * s.f(-0.5, 0.2);
        let cw = s.f(0.5, 0.9);
        b.block(
            v3(cx - cw * 0.5, top - 0.5, cz - cw * 0.4),
            v3(cx + cw * 0.5, top + rh + s.f(0.3, 1.0), cz + cw * 0.4),
        );
    }
    // Door and windows stand proud by about two grid bins of the normalised house.
    let proud = w.max(hw + found) * 0.02;
    let door_w = s.f(0.9, 1.2);
    let door_h = (hw * 0.75).min(2.2);
    let door_x = hx * s.f(-0.5, 0.5);
    let fz = hz;
    b.block(
        v3(door_x - door_w * 0.5, found, fz - 0.02),
        v3(door_x + door_w * 0.5, found + door_h, fz + proud),
    );
    let floors = if hw > 5.0 { 2 } else { 1 };
    let per_floor = s.int(1, 3);
    let win_w = s.f(0.8, 1.4);
    let win_h = (hw / floors as f32 * 0.4).min(1.5);
    let mut placed = 0;
    for f in 0..floors {
        let y = found + hw * (f as f32 + 0.55) / floors as f32;
        for i in 0..per_floor + 1 {
            let x = -hx + w * (i as f32 + 0.5) / (per_floor + 1) as f32;
            if f == 0 && (x - door_x).abs() < (door_w + win_w) * 0.6 {
                continue;
            }
            b.block(
                v3(x - win_w * 0.5, y - win_h * 0.5, fz - 0.02),
                v3(x + win_w * 0.5, y + win_h * 0.5, fz + proud),
            );
            placed += 1;
        }
    }
    if placed < 6 && s.flag(0.5, "side_windows") {
        for sx in [-1.0f32, 1.0] {
            let y = found + hw * 0.55 / floors as f32;
            b.block(
                v3(sx * hx - sx * 0.02, y - win_h * 0.5, -win_w * 0.5),
                v3(sx * hx + sx * proud, y + win_h * 0.5, win_w * 0.5),
            );
        }
    }
    if s.flag(0.35, "porch") {
        let pd = s.f(1.2, 2.2);
        let pw = (door_w * 2.5).max(w * s.f(0.3, 0.9)).min(w);
        let px = door_x.clamp(-hx + pw * 0.5, hx - pw * 0.5);
        let ph = (door_h + s.f(0.2, 0.6)).min(hw);
        let deck = found.max(0.15);
        b.block(v3(px - pw * 0.5, 0.0, fz), v3(px + pw * 0.5, deck, fz + pd));
        let posts = if pw > 3.0 { s.int(2, 4) } else { 2 };
        let round = s.chance(0.5);
        for i in 0..posts {
            let x = px - pw * 0.5 + 0.15 + (pw - 0.3) * i as f32 / (posts - 1).max(1) as f32;
            if round {
                b.cylinder(at(v3(x, deck, fz + pd - 0.15)), 0.1, found + ph - deck, 6);
            } else {
                b.block(
                    v3(x - 0.1, deck, fz + pd - 0.25),
                    v3(x + 0.1, found + ph, fz + pd - 0.05),
                );
            }
        }
        let t = 0.15;
        if s.chance(0.5) {
            b.block(
                v3(px - pw * 0.5 - 0.1, found + ph, fz),
                v3(px + pw * 0.5 + 0.1, found + ph + t, fz + pd + 0.1),
            );
        } else {
            let poly = [
                v2(fz, found + ph + 0.5),
                v2(fz, found + ph),
                v2(fz + pd + 0.1, found + ph),
                v2(fz + pd + 0.1, found + ph + t),
            ];
            b.prism(side_frame(px), &poly, pw + 0.2);
        }
    }
}

/// Towers. Y up.
pub(crate) fn tower(s: &mut Sampler, b: &mut MeshBuilder) {
    let width = s.f(3.0, 8.0);
    // The key is the width-to-height ratio: it moves normalised coordinates directly.
    let h = width / s.key(0.17, 0.5);
    let r = width * 0.5;
    let sides = s.pick([4, 6, 8, 10]);
    let phase = if sides == 4 {
        std::f32::consts::FRAC_PI_4
    } else {
        0.0
    };
    // Lathe radii of a square lathe are corner distances; scale so width stays the same.
    let k = if sides == 4 {
        std::f32::consts::SQRT_2
    } else {
        1.0
    };
    let plan_tag = match sides {
        4 => "square_plan",
        6 => "hexagonal_plan",
        8 => "octagonal_plan",
        _ => "decagonal_plan",
    };
    match s.int(0, 5) {
        0 => {
            s.tag("castle_tower");
            s.tag(plan_tag);
            let top_r = r * 1.15;
            let body_top = h * 0.88;
            b.lathe(
                at(Vec3::ZERO),
                &[
                    v2(r * k * 1.12, 0.0),
                    v2(r * k, h * 0.1),
                    v2(r * k * 0.95, body_top),
                    v2(top_r * k, body_top + h * 0.03),
                    v2(top_r * k, h),
                ],
                sides,
                phase,
            );
            if s.flag(0.4, "cone_roof") {
                b.lathe(
                    at(v3(0.0, h, 0.0)),
                    &[v2(top_r * k * 1.05, 0.0), v2(0.0, r * s.f(1.5, 3.0))],
                    sides,
                    phase,
                );
            } else {
                s.tag("merlons");
                let n = (sides * 2).min(12);
                for i in 0..n {
                    let a = std::f32::consts::TAU * (i as f32 + 0.5) / n as f32;
                    let p = v3(top_r * 0.92 * a.cos(), h, -top_r * 0.92 * a.sin());
                    let mw = top_r * std::f32::consts::PI / n as f32;
                    // Sized against the tower so merlons survive the 128-bin grid.
                    let (md, mh) = (r * 0.15, (r * 0.25).max(h * 0.025));
                    b.cuboid(at_rot_y(p + v3(0.0, mh * 0.5, 0.0), a), v3(md, mh, mw));
                }
            }
            b.block(v3(-0.7, 0.0, r * 0.9), v3(0.7, 2.4, r * 1.1));
            if s.flag(0.6, "window_slits") {
                for i in 0..s.int(1, 3) {
                    let y = h * (0.35 + 0.2 * i as f32);
                    b.block(
                        v3(-0.25, y, r * 0.85),
                        v3(0.25, y + 1.2, r * 0.95 + h * 0.015),
                    );
                }
            }
            if s.flag(0.3, "base_plinth") {
                b.block(
                    v3(-r * 1.25, 0.0, -r * 1.25),
                    v3(r * 1.25, h * 0.04, r * 1.25),
                );
            }
        }
        1 => {
            s.tag("lighthouse");
            s.tag(plan_tag);
            let r_top = r * s.f(0.5, 0.75);
            let body_h = h * 0.78;
            b.lathe(
                at(Vec3::ZERO),
                &[v2(r * k, 0.0), v2(r_top * k, body_h)],
                sides,
                phase,
            );
            b.cylinder(
                at(v3(0.0, body_h, 0.0)),
                r_top * 1.35,
                h * 0.02,
                sides.max(6),
            );
            let lantern = r_top * 0.7;
            b.cylinder(
                at(v3(0.0, body_h + h * 0.02, 0.0)),
                lantern,
                h * 0.1,
                sides.max(6),
            );
            if s.flag(0.5, "dome_cap") {
                b.lathe(
                    at(v3(0.0, body_h + h * 0.12, 0.0)),
                    &[
                        v2(lantern * 1.1, 0.0),
                        v2(lantern * 0.8, h * 0.04),
                        v2(0.0, h * 0.1),
                    ],
                    sides.max(6),
                    0.0,
                );
            } else {
                b.frustum(
                    at(v3(0.0, body_h + h * 0.12, 0.0)),
                    lantern * 1.15,
                    0.0,
                    h * 0.08,
                    sides.max(6),
                );
            }
            if s.flag(0.4, "keeper_house") {
                b.block(v3(r * 0.6, 0.0, -r * 0.6), v3(r * 2.4, r * 0.9, r * 0.6));
            }
        }
        2 => {
            s.tag("watchtower");
            let plat = h * 0.75;
            let top_half = r * s.f(0.55, 0.8);
            let lw = width * 0.05;
            let corners = [(-1.0f32, -1.0f32), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)];
            for (sx, sz) in corners {
                b.beam(
                    v3(sx * r, 0.0, sz * r),
                    v3(sx * top_half, plat, sz * top_half),
                    lw,
                );
            }
            if s.flag(0.5, "cross_braces") {
                for i in 0..4 {
                    let (ax, az) = corners[i];
                    let (bx, bz) = corners[(i + 1) % 4];
                    let lo = |x: f32, z: f32, t: f32| {
                        let half = r + (top_half - r) * t;
                        v3(x * half, plat * t, z * half)
                    };
                    b.beam(lo(ax, az, 0.1), lo(bx, bz, 0.55), lw * 0.6);
                }
            }
            if s.flag(0.4, "ladder") {
                let z = r * 1.05;
                for sx in [-1.0f32, 1.0] {
                    b.beam(
                        v3(sx * r * 0.15, 0.0, z),
                        v3(sx * r * 0.15, plat, top_half * 1.2),
                        lw * 0.5,
                    );
                }
                for i in 1..5 {
                    let t = i as f32 / 5.0;
                    let zz = z + (top_half * 1.2 - z) * t;
                    b.block(
                        v3(-r * 0.15, plat * t - lw * 0.2, zz - lw * 0.2),
                        v3(r * 0.15, plat * t + lw * 0.2, zz + lw * 0.2),
                    );
                }
            }
            b.block(
                v3(-top_half * 1.2, plat, -top_half * 1.2),
                v3(top_half * 1.2, plat + width * 0.05, top_half * 1.2),
            );
            let hut_h = h - plat - width * 0.05;
            let hut_wall = hut_h * 0.55;
            b.block(
                v3(-top_half, plat, -top_half),
                v3(top_half, plat + hut_wall, top_half),
            );
            b.convex_polytope_dyn(
                at(v3(0.0, plat + hut_wall, 0.0)),
                &[
                    v3(-top_half * 1.3, 0.0, -top_half * 1.3),
                    v3(top_half * 1.3, 0.0, -top_half * 1.3),
                    v3(top_half * 1.3, 0.0, top_half * 1.3),
                    v3(-top_half * 1.3, 0.0, top_half * 1.3),
                    v3(0.0, hut_h - hut_wall, 0.0),
                ],
                [
                    &[0usize, 1, 2, 3][..],
                    &[0, 1, 4],
                    &[1, 2, 4],
                    &[2, 3, 4],
                    &[3, 0, 4],
                ]
                .into_iter(),
            );
        }
        3 => {
            s.tag("high_rise");
            let tiers = s.int(2, 4);
            s.tag(["", "", "two_tiers", "three_tiers", "four_tiers"][tiers as usize]);
            if s.flag(0.3, "podium") {
                b.block(v3(-r * 1.3, 0.0, -r * 1.1), v3(r * 1.3, h * 0.06, r * 1.1));
            }
            let mut y = 0.0;
            let mut half = r;
            let mut depth = r * s.f(0.7, 1.0);
            for t in 0..tiers {
                let th =
                    h * if t == 0 {
                        0.55
                    } else {
                        0.45 / (tiers - 1) as f32
                    } * 0.92;
                if s.flag(0.3, "bevelled_tier") {
                    b.bevel_block(v3(-half, y, -depth), v3(half, y + th, depth), half * 0.08);
                } else {
                    b.block(v3(-half, y, -depth), v3(half, y + th, depth));
                }
                y += th;
                half *= s.f(0.6, 0.85);
                depth *= s.f(0.6, 0.85);
            }
            if s.flag(0.6, "antenna") {
                b.cylinder(at(v3(0.0, y, 0.0)), width * 0.02, h - y + h * 0.05, 5);
            }
        }
        4 => {
            s.tag("pagoda");
            let tiers = s.int(3, 5);
            s.tag(["", "", "", "three_tiers", "four_tiers", "five_tiers"][tiers as usize]);
            let mut y = 0.0;
            let th = h * 0.85 / tiers as f32;
            let mut half = r * 0.8;
            let sq = std::f32::consts::SQRT_2;
            for _ in 0..tiers {
                let wall = th * 0.6;
                b.block(v3(-half, y, -half), v3(half, y + wall, half));
                let eave = half * s.f(1.4, 1.7);
                b.lathe(
                    at(v3(0.0, y + wall, 0.0)),
                    &[
                        v2(eave * sq, 0.0),
                        v2(eave * sq, th * 0.08),
                        v2(half * 0.8 * sq, th * 0.4),
                    ],
                    4,
                    std::f32::consts::FRAC_PI_4,
                );
                y += th * 0.48 + wall * 0.0 + th * 0.52;
                half *= 0.82;
            }
            b.frustum(
                at(v3(0.0, y - th * 0.6, 0.0)),
                width * 0.04,
                width * 0.01,
                h - y + th * 0.6,
                6,
            );
        }
        _ => {
            s.tag("spire");
            s.tag(plan_tag);
            let shaft = h * s.f(0.5, 0.65);
            b.lathe(
                at(Vec3::ZERO),
                &[v2(r * k * 1.1, 0.0), v2(r * k * 0.85, shaft)],
                sides,
                phase,
            );
            if s.flag(0.6, "balcony") {
                b.cylinder(at(v3(0.0, shaft, 0.0)), r * 1.15, h * 0.025, sides.max(6));
            }
            let upper = h * 0.18;
            b.cylinder(
                at(v3(0.0, shaft + h * 0.025, 0.0)),
                r * 0.6,
                upper,
                sides.max(6),
            );
            let cone_base = shaft + h * 0.025 + upper;
            b.frustum(
                at(v3(0.0, cone_base, 0.0)),
                r * 0.75,
                0.0,
                h - cone_base,
                sides.max(6),
            );
        }
    }
}

/// Trees. Y up.
pub(crate) fn tree(s: &mut Sampler, b: &mut MeshBuilder) {
    let h = s.f(2.0, 8.0);
    // The key is the crown's spread relative to the height, which survives normalisation.
    let spread = s.key(0.18, 0.42);
    let trunk_r = s.f(0.08, 0.25) * (h / 4.0).sqrt();
    let tsides = s.pick([5, 6, 8]);
    if s.flag(0.25, "roots") {
        for i in 0..s.int(3, 4) {
            let a = 1.1 + 2.0 * i as f32;
            b.beam(
                v3(0.0, trunk_r * 2.0, 0.0),
                v3(trunk_r * 2.6 * a.cos(), 0.0, trunk_r * 2.6 * a.sin()),
                trunk_r * 0.7,
            );
        }
    }
    match s.int(0, 4) {
        0 => {
            s.tag("conifer");
            let trunk_h = h * s.f(0.15, 0.3);
            b.frustum(
                at(Vec3::ZERO),
                trunk_r,
                trunk_r * 0.7,
                trunk_h + 0.2,
                tsides,
            );
            let layers = s.int(2, 5);
            let width = h * spread;
            let csides = s.pick([5, 6, 7, 8]);
            let span = h - trunk_h;
            s.tag(
                [
                    "",
                    "",
                    "two_tiers",
                    "three_tiers",
                    "four_tiers",
                    "five_tiers",
                ][layers as usize],
            );
            for i in 0..layers {
                let f = i as f32 / layers as f32;
                let y0 = trunk_h + span * f * 0.7;
                let cr = width * (1.0 - 0.6 * f);
                // Lower tiers stop short of the tip so each reads as its own cone.
                let rest = h - y0;
                let ch = if i + 1 == layers {
                    rest
                } else {
                    rest * s.f(0.45, 0.65)
                };
                b.lathe(
                    at(v3(0.0, y0, 0.0)),
                    &[v2(cr, 0.0), v2(0.0, ch)],
                    csides,
                    f * 1.3,
                );
            }
        }
        1 => {
            s.tag("round_crown");
            let trunk_h = h * s.f(0.35, 0.55);
            b.frustum(
                at(Vec3::ZERO),
                trunk_r,
                trunk_r * 0.75,
                trunk_h + 0.3,
                tsides,
            );
            let cr = (h - trunk_h) * 0.5 * spread / 0.3;
            let blobs = s.int(1, 3);
            if blobs == 1 {
                let level = s.int(0, 1);
                let xf = Affine3A::from_scale_rotation_translation(
                    v3(1.0, s.f(0.8, 1.3), 1.0) * cr,
                    glam::Quat::IDENTITY,
                    v3(0.0, trunk_h + cr, 0.0),
                );
                b.icosphere(xf, 1.0, level);
            } else {
                s.tag("clustered_crown");
                for i in 0..blobs {
                    let a = std::f32::consts::TAU * i as f32 / blobs as f32;
                    let off = v3(cr * 0.45 * a.cos(), cr * s.f(0.9, 1.2), cr * 0.45 * a.sin());
                    b.icosphere(at(v3(0.0, trunk_h, 0.0) + off), cr * s.f(0.6, 0.8), 0);
                }
                b.icosphere(at(v3(0.0, trunk_h + cr * 1.5, 0.0)), cr * 0.6, 0);
            }
            if blobs == 1 && s.flag(0.3, "second_crown") {
                b.icosphere(at(v3(0.0, trunk_h + cr * 1.9, 0.0)), cr * 0.6, 0);
            }
            if s.flag(0.3, "branches") {
                for i in 0..2 {
                    let a = std::f32::consts::PI * i as f32 + 0.5;
                    let p0 = v3(0.0, trunk_h * 0.7, 0.0);
                    let p1 = v3(cr * 0.6 * a.cos(), trunk_h + cr * 0.4, cr * 0.6 * a.sin());
                    b.rod(p0, p1, trunk_r * 0.4, 5);
                }
            }
        }
        2 => {
            s.tag("palm");
            let lean = s.f(0.0, 0.25) * h;
            let segs = s.int(3, 5);
            let path: Vec<Vec3> = (0..=segs)
                .map(|i| {
                    let t = i as f32 / segs as f32;
                    v3(lean * t * t, h * 0.85 * t, 0.0)
                })
                .collect();
            let sec: Vec<Vec2> = super::primitives::regular_polygon(tsides, trunk_r * 0.8, 0.0);
            b.sweep(&path, &sec, Vec3::Z, false);
            let crown = path.last().copied().unwrap_or(v3(0.0, h * 0.85, 0.0));
            let leaves = s.int(5, 7);
            let ll = h * spread * 1.1;
            let leaf = super::primitives::chamfered_rect(ll * 0.25, ll * 0.03, 0.0);
            for i in 0..leaves {
                let a = std::f32::consts::TAU * i as f32 / leaves as f32;
                let dir = v3(a.cos(), 0.0, a.sin());
                let leaf_path = [
                    crown,
                    crown + dir * ll * 0.5 + v3(0.0, ll * 0.15, 0.0),
                    crown + dir * ll - v3(0.0, ll * 0.3, 0.0),
                ];
                b.sweep(&leaf_path, &leaf, Vec3::Y.cross(dir), false);
            }
            b.icosphere(at(crown), trunk_r * 1.5, 0);
        }
        3 => {
            s.tag("bare");
            let trunk_h = h * s.f(0.4, 0.6);
            b.frustum(at(Vec3::ZERO), trunk_r, trunk_r * 0.6, trunk_h, tsides);
            let top = v3(0.0, trunk_h, 0.0);
            let n = s.int(2, 4);
            let reach = h * spread * 0.8;
            for i in 0..n {
                let a = std::f32::consts::TAU * i as f32 / n as f32 + s.f(0.0, 0.8);
                let dir = v3(a.cos(), 0.0, a.sin());
                let tip = top + dir * reach + v3(0.0, (h - trunk_h) * s.f(0.6, 1.0), 0.0);
                b.frustum(
                    super::primitives::along(top - v3(0.0, trunk_r, 0.0), tip),
                    trunk_r * 0.55,
                    trunk_r * 0.15,
                    tip.distance(top),
                    5,
                );
                if s.chance(0.5) {
                    let mid = top.lerp(tip, 0.6);
                    let twig = mid + dir.cross(Vec3::Y) * reach * 0.4 + v3(0.0, reach * 0.3, 0.0);
                    b.frustum(
                        super::primitives::along(mid, twig),
                        trunk_r * 0.25,
                        trunk_r * 0.08,
                        twig.distance(mid),
                        4,
                    );
                }
            }
        }
        _ => {
            s.tag("poplar");
            let trunk_h = h * s.f(0.15, 0.3);
            b.frustum(
                at(Vec3::ZERO),
                trunk_r,
                trunk_r * 0.7,
                trunk_h + 0.3,
                tsides,
            );
            let crown_h = h - trunk_h;
            let cr = crown_h * spread * 0.7;
            let xf = Affine3A::from_scale_rotation_translation(
                v3(cr, crown_h * 0.5, cr),
                glam::Quat::IDENTITY,
                v3(0.0, trunk_h + crown_h * 0.5, 0.0),
            );
            b.uv_sphere(xf, 1.0, s.pick([6, 7, 8]), s.int(4, 6));
        }
    }
}
