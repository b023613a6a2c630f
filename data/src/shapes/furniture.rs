//! Furniture: chair, table, stool, bench, shelf, cabinet, bed, sofa.
//!
//! Every generator picks a structural layout first (which parts exist, how they are joined),
//! then sizes. The key parameter of each category (see the module docs of `shapes`) is drawn
//! through [`Sampler::key`] exactly once.

use glam::{Affine3A, Quat, Vec2, Vec3};

use super::primitives::{at, chamfered_rect, side_frame, v2, v3, MeshBuilder};
use super::sampler::Sampler;

/// How a leg is shaped.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Leg {
    /// A square post.
    Square,
    /// A cylinder with few sides.
    Round(u32),
    /// A square post narrowing towards the floor.
    Tapered,
    /// A square post leaning outwards towards the floor by the given distance.
    Splayed(f32),
}

/// Draws a leg style and records it.
pub(super) fn pick_leg(s: &mut Sampler) -> Leg {
    match s.int(0, 3) {
        0 => {
            s.tag("leg_square");
            Leg::Square
        }
        1 => {
            s.tag("leg_round");
            Leg::Round(s.pick([5, 6, 8]))
        }
        2 => {
            s.tag("leg_tapered");
            Leg::Tapered
        }
        _ => {
            s.tag("leg_splayed");
            Leg::Splayed(s.f(0.02, 0.06))
        }
    }
}

/// One leg whose top centre is at `top` and which reaches the floor (y = 0); `out` is the
/// horizontal direction a splayed leg leans towards.
pub(super) fn leg(b: &mut MeshBuilder, style: Leg, top: Vec3, w: f32, out: Vec2) {
    let foot = v3(top.x, 0.0, top.z);
    match style {
        Leg::Square => b.beam(foot, top, w),
        Leg::Round(sides) => b.cylinder(at(foot), w * 0.5, top.y, sides),
        Leg::Tapered => b.lathe(
            at(foot),
            &[v2(w * 0.42, 0.0), v2(w * 0.72, top.y)],
            4,
            std::f32::consts::FRAC_PI_4,
        ),
        Leg::Splayed(d) => {
            let o = out.normalize_or_zero() * d;
            b.beam(foot + v3(o.x, 0.0, o.y), top, w);
        }
    }
}

/// Four legs under the rectangle `[-x, x] x [-z, z]`, tops at height `top`.
pub(super) fn four_legs(b: &mut MeshBuilder, style: Leg, x: f32, z: f32, top: f32, w: f32) {
    for (sx, sz) in [(-1.0, -1.0), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
        leg(b, style, v3(sx * x, top, sz * z), w, v2(sx, sz));
    }
}

/// A placement rotated about X by `angle` (positive tips the local +Y towards -Z, a backrest
/// leaning back) and translated to `p`.
fn tilt_x(p: Vec3, angle: f32) -> Affine3A {
    Affine3A::from_rotation_translation(Quat::from_rotation_x(-angle), p)
}

/// A panel outline in the local XY plane from y = 0 to `h`, `w` wide, with a flat, chamfered
/// or arched top.
fn panel_outline(s: &mut Sampler, w: f32, h: f32) -> Vec<Vec2> {
    let x = w * 0.5;
    match s.int(0, 2) {
        0 => {
            s.tag("panel_flat");
            vec![v2(-x, 0.0), v2(x, 0.0), v2(x, h), v2(-x, h)]
        }
        1 => {
            s.tag("panel_chamfer");
            let c = x * s.f(0.2, 0.45);
            vec![
                v2(-x, 0.0),
                v2(x, 0.0),
                v2(x, h - c),
                v2(x - c, h),
                v2(-x + c, h),
                v2(-x, h - c),
            ]
        }
        _ => {
            s.tag("panel_arch");
            let rise = (h * 0.35).min(x * 0.6);
            let mut pts = vec![v2(-x, 0.0), v2(x, 0.0)];
            let steps = s.int(3, 5);
            for i in 0..=steps {
                let t = std::f32::consts::PI * i as f32 / steps as f32;
                pts.push(v2(x * t.cos(), h - rise + rise * t.sin()));
            }
            pts
        }
    }
}

/// A seat slab, as a plain box, a bevelled box or a corner-cut plan prism.
fn slab(s: &mut Sampler, b: &mut MeshBuilder, min: Vec3, max: Vec3) {
    let size = max - min;
    match s.int(0, 2) {
        0 => b.block(min, max),
        1 => b.bevel_block(min, max, s.f(0.2, 0.4) * size.min_element()),
        _ => {
            let plan = chamfered_rect(size.x, size.z, s.f(0.05, 0.2) * size.x.min(size.z));
            b.prism(
                super::primitives::plan_frame((min.y + max.y) * 0.5),
                &offset(&plan, v2((min.x + max.x) * 0.5, (min.z + max.z) * 0.5)),
                size.y,
            );
        }
    }
}

fn offset(poly: &[Vec2], d: Vec2) -> Vec<Vec2> {
    poly.iter().map(|&p| p + d).collect()
}

/// Chairs.
pub(crate) fn chair(s: &mut Sampler, b: &mut MeshBuilder) {
    let sw = s.f(0.40, 0.54);
    let sd = s.f(0.38, 0.50);
    let sh = s.f(0.40, 0.48);
    let st = s.f(0.03, 0.06);
    let bh = s.key(0.22, 0.62);
    let bt = s.f(0.025, 0.05);
    let lw = s.f(0.03, 0.05);
    let (hx, hz) = (sw * 0.5, sd * 0.5);

    #[derive(PartialEq, Clone, Copy)]
    enum Base {
        Legs(Leg),
        Pedestal,
        Star,
        Sled,
    }
    let base = match s.int(0, 5) {
        0..=2 => Base::Legs(pick_leg(s)),
        3 => Base::Pedestal,
        4 => Base::Star,
        _ => Base::Sled,
    };
    let legs = matches!(base, Base::Legs(_));
    // Backs built on posts need four legs to carry the posts.
    let back = if legs { s.int(0, 4) } else { s.int(0, 1) };
    let lean = if back >= 2 { 0.0 } else { s.f(0.0, 0.08) };

    // Seat and back.
    match back {
        0 => {
            s.tag("welded_seat_back");
            let mut poly = vec![v2(hz, sh - st), v2(hz, sh)];
            if s.flag(0.4, "waterfall_front") {
                poly = vec![
                    v2(hz - st * 0.5, sh - st),
                    v2(hz + st * 0.3, sh - st * 0.4),
                    v2(hz, sh),
                ];
            }
            poly.extend([
                v2(-hz + bt, sh),
                v2(-hz + bt - lean, sh + bh),
                v2(-hz - lean, sh + bh),
                v2(-hz, sh - st),
            ]);
            if s.chance(0.5) {
                b.bevel_prism(side_frame(0.0), &poly, sw, s.f(0.01, 0.02));
            } else {
                b.prism(side_frame(0.0), &poly, sw);
            }
        }
        _ => {
            slab(s, b, v3(-hx, sh - st, -hz), v3(hx, sh, hz));
            match back {
                1 => {
                    s.tag("panel_back");
                    let pw = sw * s.f(0.85, 1.0);
                    let outline = panel_outline(s, pw, bh);
                    let angle = (lean / bh).atan();
                    b.prism(tilt_x(v3(0.0, sh, -hz + bt * 0.5), angle), &outline, bt);
                }
                _ => {
                    // Posts: the rear legs continue up to the top rail.
                    let rail_h = s.f(0.04, 0.08);
                    let top = sh + bh;
                    b.block(
                        v3(-hx + lw, top - rail_h, -hz),
                        v3(hx - lw, top, -hz + bt.min(lw)),
                    );
                    let inner = sw - 2.0 * lw;
                    match back {
                        2 => {
                            s.tag("slat_back");
                            let n = s.int(2, 5);
                            let slat_w = inner / (n as f32 * 2.0 + 1.0);
                            for i in 0..n {
                                let x0 = -hx + lw + slat_w * (1.0 + 2.0 * i as f32);
                                b.block(
                                    v3(x0, sh, -hz + 0.005),
                                    v3(x0 + slat_w, top - rail_h, -hz + 0.005 + lw * 0.5),
                                );
                            }
                        }
                        3 => {
                            s.tag("rail_back");
                            let n = s.int(1, 3);
                            let gap = (bh - rail_h) / (n as f32 + 1.0);
                            for i in 1..=n {
                                let y = sh + gap * i as f32;
                                b.block(
                                    v3(-hx + lw, y - rail_h * 0.4, -hz),
                                    v3(hx - lw, y + rail_h * 0.4, -hz + lw * 0.6),
                                );
                            }
                        }
                        _ => {
                            s.tag("spindle_back");
                            let n = s.int(3, 6);
                            let sides = s.pick([5, 6]);
                            for i in 1..=n {
                                let x = -hx + lw + inner * i as f32 / (n as f32 + 1.0);
                                b.rod(
                                    v3(x, sh, -hz + lw * 0.5),
                                    v3(x, top - rail_h, -hz + lw * 0.5),
                                    lw * 0.25,
                                    sides,
                                );
                            }
                        }
                    }
                }
            }
        }
    }

    // Support.
    let under = sh - st;
    match base {
        Base::Legs(style) => {
            let inset = lw * 0.5;
            let posts = back >= 2;
            for (sx, sz) in [(-1.0f32, -1.0f32), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                let top = if posts && sz < 0.0 { sh + bh } else { under };
                let style = if posts && sz < 0.0 {
                    Leg::Square
                } else {
                    style
                };
                leg(
                    b,
                    style,
                    v3(sx * (hx - inset), top, sz * (hz - inset)),
                    lw,
                    v2(sx, sz),
                );
            }
            if s.flag(0.35, "stretchers") {
                let y = s.f(0.1, 0.2);
                let t = lw * 0.6;
                for sx in [-1.0f32, 1.0] {
                    let x = sx * (hx - lw * 0.5);
                    b.block(
                        v3(x - t * 0.5, y - t * 0.5, -hz + lw),
                        v3(x + t * 0.5, y + t * 0.5, hz - lw),
                    );
                }
                if s.chance(0.5) {
                    b.block(
                        v3(-hx + lw, y - t * 0.5, -t * 0.5),
                        v3(hx - lw, y + t * 0.5, t * 0.5),
                    );
                } else {
                    for sz in [-1.0f32, 1.0] {
                        let z = sz * (hz - lw * 0.5);
                        b.block(
                            v3(-hx + lw, y + t, z - t * 0.5),
                            v3(hx - lw, y + 2.0 * t, z + t * 0.5),
                        );
                    }
                }
            }
        }
        Base::Pedestal => {
            s.tag("pedestal");
            let sides = s.pick([6, 8, 10]);
            b.cylinder(
                at(v3(0.0, 0.03, 0.0)),
                s.f(0.025, 0.045),
                under - 0.03,
                sides,
            );
            b.frustum(
                at(Vec3::ZERO),
                s.f(0.18, 0.25),
                s.f(0.08, 0.14),
                s.f(0.03, 0.06),
                sides,
            );
        }
        Base::Star => {
            s.tag("star_base");
            let sides = s.pick([6, 8]);
            let foot_y = s.f(0.05, 0.09);
            b.cylinder(
                at(v3(0.0, foot_y, 0.0)),
                s.f(0.022, 0.035),
                under - foot_y,
                sides,
            );
            let n = s.pick([4, 5, 5]);
            let reach = s.f(0.24, 0.3);
            let casters = s.flag(0.5, "casters");
            for i in 0..n {
                let a = std::f32::consts::TAU * i as f32 / n as f32;
                let tip = v3(reach * a.cos(), foot_y * 0.6, reach * a.sin());
                b.beam(v3(0.0, foot_y, 0.0), tip, 0.035);
                if casters {
                    b.block(
                        tip - v3(0.02, foot_y * 0.6, 0.02),
                        tip + v3(0.02, -0.01, 0.02),
                    );
                }
            }
            if back == 0 {
                b.cylinder(at(v3(0.0, under - 0.04, 0.0)), 0.08, 0.04, sides);
            }
        }
        Base::Sled => {
            s.tag("sled_base");
            let sec = chamfered_rect(lw * 0.6, lw * 0.6, 0.0);
            for sx in [-1.0f32, 1.0] {
                let x = sx * (hx - lw);
                let path = [
                    v3(x, under, hz - 0.04),
                    v3(x, 0.012, hz),
                    v3(x, 0.012, -hz),
                    v3(x, under, -hz + 0.04),
                ];
                b.sweep(&path, &sec, Vec3::X, false);
            }
        }
    }

    // Arms.
    if legs && s.flag(0.3, "arms") {
        let ah = sh + s.f(0.17, 0.26).min(bh * 0.8);
        let aw = s.f(0.04, 0.06);
        let panels = s.flag(0.35, "arm_panels");
        for sx in [-1.0f32, 1.0] {
            let x = sx * (hx + aw * 0.5);
            b.block(
                v3(x - aw * 0.5, ah - 0.03, -hz),
                v3(x + aw * 0.5, ah, hz + 0.02),
            );
            if panels {
                b.block(
                    v3(x - aw * 0.25, sh - st, -hz + 0.02),
                    v3(x + aw * 0.25, ah - 0.03, hz - 0.02),
                );
            } else {
                b.block(
                    v3(x - aw * 0.3, sh - st, hz - aw),
                    v3(x + aw * 0.3, ah - 0.03, hz - aw * 0.4),
                );
            }
        }
    }
    if back != 0 && s.flag(0.25, "cushion") {
        b.bevel_block(
            v3(-hx + 0.02, sh, -hz + bt + 0.01),
            v3(hx - 0.02, sh + 0.05, hz - 0.02),
            0.015,
        );
    }
}

/// Tables.
pub(crate) fn table(s: &mut Sampler, b: &mut MeshBuilder) {
    let h = s.key(0.40, 1.05);
    let tt = s.f(0.025, 0.06);
    let shape = s.int(0, 4);
    let (w, d, round) = match shape {
        0 | 1 => {
            s.tag("rect_top");
            let w = s.f(0.8, 1.8);
            (w, w * s.f(0.45, 0.8), false)
        }
        2 => {
            s.tag("square_top");
            let w = s.f(0.6, 1.0);
            (w, w, false)
        }
        3 => {
            s.tag("round_top");
            let w = s.f(0.6, 1.3);
            (w, w, true)
        }
        _ => {
            s.tag("oval_top");
            let w = s.f(1.0, 1.8);
            (w, w * s.f(0.55, 0.7), true)
        }
    };
    let under = h - tt;
    // Top.
    if round {
        let sides = s.pick([8, 10, 12]);
        let xf = Affine3A::from_scale_rotation_translation(
            v3(1.0, 1.0, d / w),
            Quat::IDENTITY,
            v3(0.0, under, 0.0),
        );
        let r = w * 0.5;
        if s.flag(0.5, "bevelled_edge") {
            let e = tt * 0.4;
            b.lathe(xf, &[v2(r - e, 0.0), v2(r, e), v2(r, tt)], sides, 0.0);
        } else {
            b.cylinder(xf, r, tt, sides);
        }
    } else {
        slab(s, b, v3(-w * 0.5, under, -d * 0.5), v3(w * 0.5, h, d * 0.5));
    }
    let lw = s.f(0.04, 0.07);
    let support = if round {
        s.int(0, 3)
    } else {
        [0, 0, 4, 5, 2][s.int(0, 4) as usize]
    };
    match support {
        0 | 1 => {
            // Legs: four under a rectangle, four or three under a round top.
            let style = pick_leg(s);
            let three = round && support == 1;
            if three {
                s.tag("three_legs");
                let r = w * 0.5 * s.f(0.55, 0.75);
                for i in 0..3 {
                    let a = std::f32::consts::TAU * i as f32 / 3.0 + std::f32::consts::FRAC_PI_2;
                    let dir = v2(a.cos(), a.sin() * d / w);
                    leg(b, style, v3(dir.x * r, under, dir.y * r), lw, dir);
                }
            } else {
                let (x, z) = if round {
                    let f = s.f(0.5, 0.65) * std::f32::consts::FRAC_1_SQRT_2;
                    (w * f, d * f)
                } else {
                    let inset = s.f(0.03, 0.1);
                    (w * 0.5 - inset - lw * 0.5, d * 0.5 - inset - lw * 0.5)
                };
                four_legs(b, style, x, z, under, lw);
                if s.flag(0.45, "apron") {
                    let ah = s.f(0.06, 0.1);
                    // Thick enough for the 128-bin grid of a long table.
                    let t = (w * 0.015).max(0.02);
                    b.block(v3(-x, under - ah, z - t), v3(x, under, z));
                    b.block(v3(-x, under - ah, -z), v3(x, under, -z + t));
                    b.block(v3(-x, under - ah, -z), v3(-x + t, under, z));
                    b.block(v3(x - t, under - ah, -z), v3(x, under, z));
                    if !round && s.flag(0.3, "drawer") {
                        let ft = w * 0.015;
                        b.block(
                            v3(-x * 0.4, under - ah * 0.9, z),
                            v3(x * 0.4, under - ah * 0.1, z + ft),
                        );
                        b.cylinder(
                            Affine3A::from_rotation_translation(
                                Quat::from_rotation_x(std::f32::consts::FRAC_PI_2),
                                v3(0.0, under - ah * 0.5, z + ft * 0.8),
                            ),
                            w * 0.012,
                            w * 0.02,
                            6,
                        );
                    }
                }
                if s.flag(0.25, "lower_shelf") {
                    let y = h * s.f(0.12, 0.25);
                    b.block(v3(-x, y, -z), v3(x, y + 0.02, z));
                }
            }
        }
        2 | 3 => {
            s.tag("pedestal");
            let sides = s.pick([6, 8, 10]);
            let r = s.f(0.04, 0.09);
            if s.flag(0.4, "turned_column") {
                let profile = [
                    v2(r * 1.3, 0.0),
                    v2(r * 0.8, under * 0.15),
                    v2(r * 1.4, under * 0.45),
                    v2(r * 0.7, under * 0.8),
                    v2(r * 1.1, under),
                ];
                b.lathe(at(Vec3::ZERO), &profile, sides, 0.0);
            } else {
                b.cylinder(at(Vec3::ZERO), r, under, sides);
            }
            if support == 2 {
                s.tag("disc_base");
                b.frustum(
                    at(Vec3::ZERO),
                    w.min(d) * s.f(0.25, 0.35),
                    r * 1.5,
                    s.f(0.03, 0.06),
                    sides,
                );
            } else {
                s.tag("feet_base");
                let n = s.pick([3, 4]);
                let reach = w.min(d) * s.f(0.28, 0.38);
                for i in 0..n {
                    let a = std::f32::consts::TAU * i as f32 / n as f32;
                    b.beam(
                        v3(0.0, 0.04, 0.0),
                        v3(reach * a.cos(), 0.025, reach * a.sin()),
                        lw,
                    );
                }
            }
        }
        4 => {
            s.tag("trestle");
            let x = w * 0.5 - s.f(0.1, 0.2);
            let pt = s.f(0.04, 0.07);
            let crossed = s.flag(0.35, "x_trestle");
            for sx in [-1.0f32, 1.0] {
                let cx = sx * x;
                b.block(v3(cx - pt, 0.0, -d * 0.4), v3(cx + pt, 0.05, d * 0.4));
                b.block(
                    v3(cx - pt, under - 0.04, -d * 0.4),
                    v3(cx + pt, under, d * 0.4),
                );
                if crossed {
                    b.beam(v3(cx, 0.05, -d * 0.35), v3(cx, under - 0.04, d * 0.35), pt);
                    b.beam(v3(cx, 0.05, d * 0.35), v3(cx, under - 0.04, -d * 0.35), pt);
                } else {
                    b.block(
                        v3(cx - pt * 0.5, 0.05, -d * 0.12),
                        v3(cx + pt * 0.5, under - 0.04, d * 0.12),
                    );
                }
            }
            let y = under * s.f(0.2, 0.5);
            b.block(v3(-x, y - 0.03, -0.025), v3(x, y + 0.03, 0.025));
        }
        _ => {
            s.tag("panel_ends");
            let t = s.f(0.03, 0.06);
            let x = w * 0.5 - s.f(0.0, 0.1);
            for sx in [-1.0f32, 1.0] {
                b.block(
                    v3(sx * x - t * 0.5, 0.0, -d * 0.45),
                    v3(sx * x + t * 0.5, under, d * 0.45),
                );
            }
            if s.flag(0.5, "modesty_panel") {
                b.block(v3(-x, under * 0.4, -d * 0.3), v3(x, under, -d * 0.3 + 0.02));
            }
        }
    }
}

/// Stools.
pub(crate) fn stool(s: &mut Sampler, b: &mut MeshBuilder) {
    let h = s.key(0.35, 0.85);
    let st = s.f(0.03, 0.06);
    let under = h - st;
    let round = s.chance(0.65);
    let r = s.f(0.14, 0.21);
    let sides = s.pick([6, 8, 10, 12]);
    if round {
        s.tag("round_seat");
        if s.flag(0.4, "dished_seat") {
            b.lathe(
                at(v3(0.0, under, 0.0)),
                &[
                    v2(r * 0.8, 0.0),
                    v2(r, st * 0.6),
                    v2(r * 0.95, st),
                    v2(0.0, st * 0.7),
                ],
                sides,
                0.0,
            );
        } else {
            b.cylinder(at(v3(0.0, under, 0.0)), r, st, sides);
        }
    } else {
        s.tag("square_seat");
        slab(
            s,
            b,
            v3(-r * 0.85, under, -r * 0.85),
            v3(r * 0.85, h, r * 0.85),
        );
    }
    let lw = s.f(0.025, 0.045);
    match s.int(0, 4) {
        0..=2 => {
            let n = if s.chance(0.4) { 3 } else { 4 };
            s.tag(if n == 3 { "three_legs" } else { "four_legs" });
            let splay = if s.flag(0.5, "splayed") {
                s.f(0.03, 0.09)
            } else {
                0.0
            };
            let round_legs = s.chance(0.5);
            let leg_sides = s.pick([5, 6]);
            let ri = r * 0.65;
            let phase = if round {
                0.0
            } else {
                std::f32::consts::FRAC_PI_4
            };
            let mut tops = Vec::new();
            let mut feet = Vec::new();
            for i in 0..n {
                let a = phase + std::f32::consts::TAU * i as f32 / n as f32;
                let dir = v3(a.cos(), 0.0, a.sin());
                let top = dir * ri + v3(0.0, under, 0.0);
                let foot = dir * (ri + splay);
                if round_legs {
                    b.rod(foot, top, lw * 0.5, leg_sides);
                } else {
                    b.beam(foot, top, lw);
                }
                tops.push(top);
                feet.push(foot);
            }
            if s.flag(0.5, "rungs") {
                let rings = if h > 0.6 && s.chance(0.5) { 2 } else { 1 };
                for k in 0..rings {
                    let t = 0.3 + 0.25 * k as f32;
                    for i in 0..n as usize {
                        let j = (i + 1) % n as usize;
                        let p = feet[i].lerp(tops[i], t);
                        let q = feet[j].lerp(tops[j], t + 0.05 * (i % 2) as f32);
                        b.rod(p, q, lw * 0.3, 5);
                    }
                }
            } else if h > 0.6 && s.flag(0.5, "foot_ring") {
                let t = 0.3;
                let ring_r = (ri + splay * (1.0 - t)) * 1.02;
                let pts: Vec<Vec3> = (0..8)
                    .map(|i| {
                        let a = std::f32::consts::TAU * i as f32 / 8.0;
                        v3(ring_r * a.cos(), under * t, ring_r * a.sin())
                    })
                    .collect();
                b.sweep(&pts, &chamfered_rect(0.02, 0.02, 0.0), Vec3::Y, true);
            }
        }
        3 => {
            s.tag("pedestal");
            b.cylinder(at(Vec3::ZERO), s.f(0.15, 0.22), s.f(0.02, 0.04), sides);
            b.cylinder(at(Vec3::ZERO), s.f(0.02, 0.04), under, s.pick([6, 8]));
            if h > 0.55 && s.flag(0.6, "foot_ring") {
                let ring_r = s.f(0.14, 0.19);
                let pts: Vec<Vec3> = (0..sides)
                    .map(|i| {
                        let a = std::f32::consts::TAU * i as f32 / sides as f32;
                        v3(ring_r * a.cos(), under * 0.35, ring_r * a.sin())
                    })
                    .collect();
                b.sweep(&pts, &chamfered_rect(0.018, 0.018, 0.0), Vec3::Y, true);
                for a in [0.0f32, std::f32::consts::PI] {
                    b.beam(
                        v3(0.0, under * 0.35, 0.0),
                        v3(ring_r * a.cos(), under * 0.35, ring_r * a.sin()),
                        0.015,
                    );
                }
            }
        }
        _ => {
            s.tag("drum");
            let r0 = r * s.f(0.7, 1.0);
            let profile = [
                v2(r0, 0.0),
                v2(r * s.f(0.85, 1.0), under * 0.5),
                v2(r * 0.95, under),
            ];
            b.lathe(at(Vec3::ZERO), &profile, sides, 0.0);
        }
    }
    if s.flag(0.2, "cushion") {
        b.lathe(
            at(v3(0.0, h, 0.0)),
            &[v2(r * 0.9, 0.0), v2(r * 0.85, 0.03), v2(0.0, 0.04)],
            sides,
            0.0,
        );
    }
}

/// Benches.
pub(crate) fn bench(s: &mut Sampler, b: &mut MeshBuilder) {
    let l = s.key(0.9, 2.2);
    let d = s.f(0.3, 0.45);
    let h = s.f(0.4, 0.48);
    let t = s.f(0.03, 0.06);
    let under = h - t;
    let (hx, hz) = (l * 0.5, d * 0.5);
    if s.flag(0.45, "slatted_seat") {
        let n = s.int(2, 4);
        let gap = s.f(0.01, 0.025);
        let sw = (d - gap * (n as f32 - 1.0)) / n as f32;
        for i in 0..n {
            let z0 = -hz + i as f32 * (sw + gap);
            b.block(v3(-hx, under, z0), v3(hx, h, z0 + sw));
        }
    } else {
        slab(s, b, v3(-hx, under, -hz), v3(hx, h, hz));
    }
    let inset = s.f(0.05, 0.15);
    let lw = s.f(0.04, 0.07);
    let lx = hx - inset;
    match s.int(0, 3) {
        0 => {
            s.tag("slab_ends");
            let pt = s.f(0.03, 0.06);
            let poly: Vec<Vec2> = if s.flag(0.5, "bracket_feet") {
                let f = d * 0.25;
                let fh = under * 0.25;
                vec![
                    v2(-hz * 0.9, 0.0),
                    v2(-hz * 0.9 + f, 0.0),
                    v2(-hz * 0.9 + f, fh),
                    v2(hz * 0.9 - f, fh),
                    v2(hz * 0.9 - f, 0.0),
                    v2(hz * 0.9, 0.0),
                    v2(hz * 0.9, under),
                    v2(-hz * 0.9, under),
                ]
            } else {
                let taper = s.f(0.0, 0.1);
                vec![
                    v2(-hz * 0.9 - taper, 0.0),
                    v2(hz * 0.9 + taper, 0.0),
                    v2(hz * 0.85, under),
                    v2(-hz * 0.85, under),
                ]
            };
            for sx in [-1.0f32, 1.0] {
                b.prism(side_frame(sx * lx), &poly, pt);
            }
        }
        1 | 2 => {
            let style = pick_leg(s);
            four_legs(b, style, lx, hz - lw, under, lw);
            if l > 1.6 && s.flag(0.5, "middle_legs") {
                for sz in [-1.0f32, 1.0] {
                    leg(b, style, v3(0.0, under, sz * (hz - lw)), lw, v2(0.0, sz));
                }
            }
            if s.flag(0.4, "stretcher") {
                b.block(
                    v3(-lx, under * 0.3, -0.02),
                    v3(lx, under * 0.3 + 0.04, 0.02),
                );
            }
        }
        _ => {
            s.tag("a_frame");
            for sx in [-1.0f32, 1.0] {
                let x = sx * lx;
                b.beam(v3(x, 0.0, -hz * 0.9), v3(x, under, -hz * 0.2), lw);
                b.beam(v3(x, 0.0, hz * 0.9), v3(x, under, hz * 0.2), lw);
                b.block(
                    v3(x - lw * 0.5, under - 0.04, -hz),
                    v3(x + lw * 0.5, under, hz),
                );
            }
            b.block(
                v3(-lx, under * 0.35, -0.02),
                v3(lx, under * 0.35 + 0.04, 0.02),
            );
        }
    }
    if s.flag(0.35, "backrest") {
        let bh = s.f(0.3, 0.45);
        let lean = s.f(0.0, 0.1);
        let pw = lw.min(0.05);
        for sx in [-1.0f32, 1.0] {
            b.beam(
                v3(sx * lx, h, -hz + pw * 0.5),
                v3(sx * lx, h + bh, -hz + pw * 0.5 - lean),
                pw,
            );
        }
        let n = s.int(1, 3);
        for i in 0..n {
            let f = 1.0 - i as f32 * 0.3;
            let y = h + bh * f;
            let z = -hz + pw * 0.5 - lean * f;
            b.block(v3(-hx, y - 0.06, z - 0.035), v3(hx, y, z - 0.01));
        }
        if s.flag(0.4, "armrests") {
            for sx in [-1.0f32, 1.0] {
                let x = sx * lx;
                b.block(v3(x - 0.03, h + 0.2, -hz), v3(x + 0.03, h + 0.23, hz));
                b.block(v3(x - 0.02, h, hz - 0.06), v3(x + 0.02, h + 0.2, hz - 0.02));
            }
        }
    }
}

/// Shelves and bookcases.
pub(crate) fn shelf(s: &mut Sampler, b: &mut MeshBuilder) {
    let hgt = s.key(0.6, 2.0);
    let w = s.f(0.5, 1.2);
    let d = s.f(0.22, 0.4);
    let t = s.f(0.02, 0.032);
    let (hx, hz) = (w * 0.5, d * 0.5);
    let n = ((hgt / s.f(0.3, 0.45)).round() as u32).clamp(1, 5);
    let style = s.int(0, 4);
    let mut shelf_tops: Vec<(f32, f32, f32)> = Vec::new(); // (y, x0, x1) of shelf surfaces
    match style {
        0 | 1 => {
            s.tag("bookcase");
            let base = if s.flag(0.4, "plinth") {
                let p = s.f(0.05, 0.1);
                b.block(v3(-hx + t, 0.0, hz - t - 0.01), v3(hx - t, p, hz - 0.01));
                p
            } else if s.flag(0.5, "feet") {
                let p = s.f(0.03, 0.08);
                for (sx, sz) in [(-1.0f32, -1.0f32), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                    let c = v3(sx * (hx - 0.03), 0.0, sz * (hz - 0.03));
                    b.block(c - v3(0.02, 0.0, 0.02), c + v3(0.02, p, 0.02));
                }
                p
            } else {
                0.0
            };
            let over = s.flag(0.4, "top_over");
            let side_top = if over { hgt - t } else { hgt };
            for sx in [-1.0f32, 1.0] {
                b.block(v3(sx * hx - sx * t, base, -hz), v3(sx * hx, side_top, hz));
            }
            if over {
                b.block(v3(-hx - 0.01, hgt - t, -hz), v3(hx + 0.01, hgt, hz + 0.01));
            } else {
                b.block(v3(-hx + t, hgt - t, -hz), v3(hx - t, hgt, hz));
            }
            let bottom = base.max(0.0);
            b.block(v3(-hx + t, bottom, -hz), v3(hx - t, bottom + t, hz));
            let span = hgt - t - bottom - t;
            for i in 1..n {
                let y = bottom + t + span * i as f32 / n as f32;
                b.block(v3(-hx + t, y - t, -hz), v3(hx - t, y, hz));
                shelf_tops.push((y, -hx + t, hx - t));
            }
            shelf_tops.push((bottom + t, -hx + t, hx - t));
            if s.flag(0.6, "back_panel") {
                b.block(v3(-hx + t, bottom, -hz), v3(hx - t, hgt - t, -hz + 0.01));
            }
        }
        2 => {
            s.tag("open_frame");
            let p = s.f(0.025, 0.04);
            for (sx, sz) in [(-1.0f32, -1.0f32), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                let c = v3(sx * (hx - p * 0.5), 0.0, sz * (hz - p * 0.5));
                b.block(c - v3(p * 0.5, 0.0, p * 0.5), c + v3(p * 0.5, hgt, p * 0.5));
            }
            let boards = n + 1;
            for i in 0..boards {
                let y = 0.08 + (hgt - 0.08 - t) * i as f32 / (boards - 1).max(1) as f32;
                b.block(v3(-hx, y, -hz), v3(hx, y + t, hz));
                shelf_tops.push((y + t, -hx + p, hx - p));
            }
            if s.flag(0.35, "cross_brace") {
                b.beam(
                    v3(-hx + p, 0.08, -hz + 0.01),
                    v3(hx - p, hgt, -hz + 0.01),
                    0.015,
                );
                b.beam(
                    v3(hx - p, 0.08, -hz + 0.01),
                    v3(-hx + p, hgt, -hz + 0.01),
                    0.015,
                );
            }
        }
        3 => {
            s.tag("ladder");
            let foot = d * s.f(1.0, 1.4);
            let rail = s.f(0.03, 0.05);
            let z_at = |y: f32| foot * 0.5 - (foot - 0.05) * (y / hgt);
            for sx in [-1.0f32, 1.0] {
                b.beam(
                    v3(sx * hx, 0.0, z_at(0.0)),
                    v3(sx * hx, hgt, z_at(hgt)),
                    rail,
                );
            }
            let boards = n + 1;
            for i in 0..boards {
                let y = 0.1 + (hgt - 0.25) * i as f32 / boards as f32;
                let zf = z_at(y);
                let depth = (foot - 0.05) * (1.0 - y / hgt) + 0.08;
                b.block(
                    v3(-hx + rail * 0.5, y, zf - depth),
                    v3(hx - rail * 0.5, y + t, zf),
                );
                shelf_tops.push((y + t, -hx + rail, hx - rail));
            }
        }
        _ => {
            s.tag("cubby");
            let cols = s.int(2, 3);
            let rows = n.clamp(2, 4);
            b.block(v3(-hx, 0.0, -hz), v3(hx, t, hz));
            b.block(v3(-hx, hgt - t, -hz), v3(hx, hgt, hz));
            for sx in [-1.0f32, 1.0] {
                b.block(v3(sx * hx - sx * t, t, -hz), v3(sx * hx, hgt - t, hz));
            }
            for c in 1..cols {
                let x = -hx + w * c as f32 / cols as f32;
                b.block(v3(x - t * 0.5, t, -hz), v3(x + t * 0.5, hgt - t, hz));
            }
            for r in 1..rows {
                let y = hgt * r as f32 / rows as f32;
                b.block(v3(-hx + t, y - t * 0.5, -hz), v3(hx - t, y + t * 0.5, hz));
                shelf_tops.push((y + t * 0.5, -hx + t, -hx + w / cols as f32 - t * 0.5));
            }
            shelf_tops.push((t, -hx + t, -hx + w / cols as f32 - t * 0.5));
        }
    }
    if s.flag(0.45, "books") {
        let mut left = 10;
        for &(y, x0, x1) in shelf_tops.iter().take(3) {
            let count = s.int(2, 5).min(left);
            left -= count;
            let mut x = x0 + s.f(0.0, 0.1);
            for _ in 0..count {
                let bw = s.f(0.025, 0.05);
                let bh = s.f(0.15, 0.26).min(hgt / (n as f32 + 1.0) * 0.8);
                if x + bw > x1 {
                    break;
                }
                b.block(
                    v3(x, y, -hz + 0.02),
                    v3(x + bw, y + bh, -hz + 0.02 + d * s.f(0.6, 0.85)),
                );
                x += bw + 0.003;
            }
        }
    }
}

/// Cabinets, dressers, wardrobes, nightstands.
pub(crate) fn cabinet(s: &mut Sampler, b: &mut MeshBuilder) {
    let hgt = s.key(0.45, 2.0);
    let w = if hgt > 1.3 {
        s.f(0.8, 1.4)
    } else {
        s.f(0.4, 1.6)
    };
    let d = s.f(0.35, 0.6);
    let (hx, hz) = (w * 0.5, d * 0.5);
    let base = match s.int(0, 3) {
        0 => {
            s.tag("legs");
            let lh = s.f(0.08, 0.2);
            let style = match s.int(0, 2) {
                0 => Leg::Square,
                1 => Leg::Round(6),
                _ => Leg::Tapered,
            };
            four_legs(b, style, hx - 0.04, hz - 0.04, lh, 0.045);
            lh
        }
        1 => {
            s.tag("plinth");
            let p = s.f(0.05, 0.1);
            b.block(v3(-hx + 0.03, 0.0, -hz + 0.03), v3(hx - 0.03, p, hz - 0.03));
            p
        }
        2 => {
            s.tag("feet");
            let p = s.f(0.03, 0.06);
            for (sx, sz) in [(-1.0f32, -1.0f32), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                b.cylinder(at(v3(sx * (hx - 0.04), 0.0, sz * (hz - 0.04))), 0.025, p, 6);
            }
            p
        }
        _ => 0.0,
    };
    let top_plate = s.flag(0.5, "top_plate");
    let body_top = if top_plate { hgt - 0.025 } else { hgt };
    if s.flag(0.3, "bevelled_body") {
        b.bevel_block(v3(-hx, base, -hz), v3(hx, body_top, hz), 0.015);
    } else {
        b.block(v3(-hx, base, -hz), v3(hx, body_top, hz));
    }
    if top_plate {
        let o = s.f(0.0, 0.03);
        b.block(v3(-hx - o, body_top, -hz), v3(hx + o, hgt, hz + o));
    }
    let knobs = s.chance(0.5);
    let handle = |b: &mut MeshBuilder, c: Vec3, vertical: bool| {
        if knobs {
            b.cylinder(
                Affine3A::from_rotation_translation(
                    Quat::from_rotation_x(std::f32::consts::FRAC_PI_2),
                    c,
                ),
                0.012,
                0.025,
                6,
            );
        } else if vertical {
            b.block(c + v3(-0.008, -0.06, 0.0), c + v3(0.008, 0.06, 0.02));
        } else {
            b.block(c + v3(-0.06, -0.008, 0.0), c + v3(0.06, 0.008, 0.02));
        }
    };
    let m = 0.02; // margin between fronts
    let zf = hz;
    let ft = 0.015; // front thickness
    let inner_h = body_top - base;
    let doors = |b: &mut MeshBuilder, y0: f32, y1: f32, two: bool| {
        if two {
            for sx in [-1.0f32, 1.0] {
                let (x0, x1) = if sx < 0.0 {
                    (-hx + m, -m * 0.5)
                } else {
                    (m * 0.5, hx - m)
                };
                b.block(v3(x0, y0 + m, zf), v3(x1, y1 - m, zf + ft));
                handle(b, v3(sx * m * 2.5, (y0 + y1) * 0.5, zf + ft), true);
            }
        } else {
            b.block(v3(-hx + m, y0 + m, zf), v3(hx - m, y1 - m, zf + ft));
            handle(b, v3(hx - 0.06, (y0 + y1) * 0.5, zf + ft), true);
        }
    };
    let drawers = |b: &mut MeshBuilder, y0: f32, y1: f32, count: u32, x0: f32, x1: f32| {
        let dh = (y1 - y0) / count as f32;
        for i in 0..count {
            let a = y0 + dh * i as f32;
            b.block(
                v3(x0 + m, a + m * 0.5, zf),
                v3(x1 - m, a + dh - m * 0.5, zf + ft),
            );
            handle(b, v3((x0 + x1) * 0.5, a + dh * 0.5, zf + ft), false);
        }
    };
    let two_doors = w > 0.6;
    match s.int(0, 3) {
        0 => {
            s.tag("doors");
            doors(b, base, body_top, two_doors);
        }
        1 => {
            s.tag("drawers");
            let count = ((inner_h / 0.2).round() as u32).clamp(2, 5);
            drawers(b, base, body_top, count, -hx, hx);
        }
        2 => {
            s.tag("drawers_over_doors");
            let split = base + inner_h * s.f(0.55, 0.8);
            let count = if hgt > 1.2 { 2 } else { 1 };
            drawers(b, split, body_top, count, -hx, hx);
            doors(b, base, split, two_doors);
        }
        _ => {
            s.tag("drawer_columns");
            let count = ((inner_h / 0.22).round() as u32).clamp(2, 4);
            drawers(b, base, body_top, count, -hx, 0.0);
            drawers(b, base, body_top, count, 0.0, hx);
        }
    }
}

/// Beds.
pub(crate) fn bed(s: &mut Sampler, b: &mut MeshBuilder) {
    let w = s.key(0.9, 2.0);
    let l = s.f(1.9, 2.2);
    let (hx, hz) = (w * 0.5, l * 0.5);
    let frame_top = s.f(0.22, 0.38);
    let frame_bottom = match s.int(0, 2) {
        0 => {
            let lh = s.f(0.08, 0.2);
            let style = pick_leg(s);
            four_legs(b, style, hx - 0.05, hz - 0.05, lh, 0.06);
            lh
        }
        1 => {
            s.tag("plinth");
            b.block(
                v3(-hx + 0.08, 0.0, -hz + 0.08),
                v3(hx - 0.08, 0.08, hz - 0.08),
            );
            0.08
        }
        _ => {
            s.tag("box_base");
            0.0
        }
    };
    if s.chance(0.4) {
        b.bevel_block(v3(-hx, frame_bottom, -hz), v3(hx, frame_top, hz), 0.02);
    } else {
        b.block(v3(-hx, frame_bottom, -hz), v3(hx, frame_top, hz));
    }
    let mh = s.f(0.14, 0.25);
    let mi = s.f(0.0, 0.04);
    let mattress_top = frame_top + mh;
    b.bevel_block(
        v3(-hx + mi, frame_top, -hz + mi),
        v3(hx - mi, mattress_top, hz - mi),
        s.f(0.03, 0.06),
    );
    // Headboard at the back (-z).
    let hb_top = mattress_top + s.f(0.3, 0.75);
    let ht = s.f(0.04, 0.08);
    let board =
        |s: &mut Sampler, b: &mut MeshBuilder, z: f32, top: f32, foot: bool| match s.int(0, 3) {
            0 => {
                s.tag(if foot { "foot_panel" } else { "head_panel" });
                let outline = panel_outline(s, w, top);
                b.prism(at(v3(0.0, 0.0, z)), &outline, ht);
            }
            1 => {
                s.tag(if foot { "foot_slats" } else { "head_slats" });
                let p = ht * 1.2;
                for sx in [-1.0f32, 1.0] {
                    b.block(
                        v3(sx * hx - p * 0.5, 0.0, z - p * 0.5),
                        v3(sx * hx + p * 0.5, top, z + p * 0.5),
                    );
                }
                b.block(
                    v3(-hx, top - 0.07, z - ht * 0.4),
                    v3(hx, top - 0.01, z + ht * 0.4),
                );
                let n = s.int(3, 6);
                for i in 1..=n {
                    let x = -hx + w * i as f32 / (n as f32 + 1.0);
                    b.block(
                        v3(x - 0.02, frame_top, z - ht * 0.25),
                        v3(x + 0.02, top - 0.07, z + ht * 0.25),
                    );
                }
            }
            2 => {
                s.tag(if foot { "foot_posts" } else { "head_posts" });
                let sides = s.pick([6, 8]);
                for sx in [-1.0f32, 1.0] {
                    b.cylinder(at(v3(sx * hx, 0.0, z)), 0.04, top + 0.06, sides);
                }
                b.block(
                    v3(-hx + 0.03, frame_top, z - ht * 0.3),
                    v3(hx - 0.03, top, z + ht * 0.3),
                );
            }
            _ => {
                s.tag(if foot {
                    "foot_upholstered"
                } else {
                    "head_upholstered"
                });
                b.bevel_block(
                    v3(-hx - 0.02, frame_bottom, z - ht),
                    v3(hx + 0.02, top, z + ht),
                    0.03,
                );
            }
        };
    board(s, b, -hz - ht * 0.5, hb_top, false);
    if s.chance(0.5) {
        let ft = mattress_top + s.f(-0.1, 0.2);
        board(s, b, hz + ht * 0.5, ft, true);
    }
    let pillows = if w < 1.3 { 1 } else { s.int(1, 2) };
    let pw = (w - 0.2) / pillows as f32;
    for i in 0..pillows {
        let x0 = -hx + 0.1 + pw * i as f32;
        let ph = s.f(0.08, 0.14);
        let min = v3(x0 + 0.03, mattress_top - 0.01, -hz + 0.06);
        let max = v3(
            x0 + pw - 0.03,
            mattress_top + ph,
            -hz + 0.06 + s.f(0.3, 0.45),
        );
        if s.chance(0.5) {
            b.bevel_block(min, max, ph * 0.35);
        } else {
            let profile = chamfered_rect(max.z - min.z, max.y - min.y, ph * 0.35);
            b.prism(
                side_frame((min.x + max.x) * 0.5),
                &offset(&profile, v2((min.z + max.z) * 0.5, (min.y + max.y) * 0.5)),
                max.x - min.x,
            );
        }
    }
    if s.flag(0.4, "blanket") {
        let z0 = -hz + l * s.f(0.3, 0.45);
        b.block(
            v3(-hx + mi - 0.02, mattress_top - 0.1, z0),
            v3(hx - mi + 0.02, mattress_top + 0.025, hz - mi + 0.02),
        );
    }
    if s.flag(0.12, "canopy") {
        let top = hb_top.max(1.8);
        for (sx, sz) in [(-1.0f32, -1.0f32), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
            b.cylinder(at(v3(sx * hx, 0.0, sz * hz)), 0.035, top, 6);
        }
        b.block(v3(-hx, top - 0.06, -hz - 0.03), v3(hx, top, -hz + 0.03));
        b.block(v3(-hx, top - 0.06, hz - 0.03), v3(hx, top, hz + 0.03));
        b.block(v3(-hx - 0.03, top - 0.06, -hz), v3(-hx + 0.03, top, hz));
        b.block(v3(hx - 0.03, top - 0.06, -hz), v3(hx + 0.03, top, hz));
    }
}

/// Sofas.
pub(crate) fn sofa(s: &mut Sampler, b: &mut MeshBuilder) {
    let l = s.key(1.2, 2.6);
    let d = s.f(0.8, 1.0);
    let seat_h = s.f(0.4, 0.47);
    let back_h = s.f(0.72, 0.95);
    let seats = if l < 1.5 {
        1
    } else if l < 2.0 {
        2
    } else {
        3
    };
    let (hx, hz) = (l * 0.5, d * 0.5);
    let leg_h = match s.int(0, 3) {
        0 => {
            s.tag("legs_round");
            let lh = s.f(0.06, 0.15);
            for (sx, sz) in [(-1.0f32, -1.0f32), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                b.frustum(
                    at(v3(sx * (hx - 0.06), 0.0, sz * (hz - 0.06))),
                    0.018,
                    0.028,
                    lh,
                    6,
                );
            }
            lh
        }
        1 => {
            s.tag("legs_block");
            let lh = s.f(0.04, 0.1);
            four_legs(b, Leg::Square, hx - 0.05, hz - 0.05, lh, 0.05);
            lh
        }
        2 => {
            s.tag("legs_splayed");
            let lh = s.f(0.1, 0.18);
            four_legs(b, Leg::Splayed(0.04), hx - 0.08, hz - 0.08, lh, 0.035);
            lh
        }
        _ => {
            s.tag("plinth");
            0.0
        }
    };
    let arm = s.int(0, 3);
    let aw = match arm {
        0 => 0.0,
        1 => s.f(0.12, 0.22),
        2 => s.f(0.14, 0.24),
        _ => s.f(0.04, 0.08),
    };
    let ix = hx - aw;
    let base_top = seat_h - s.f(0.1, 0.16);
    let back_t = s.f(0.15, 0.25);
    let lean = s.f(0.0, 0.1);
    if s.flag(0.45, "welded_body") {
        let poly = [
            v2(hz, leg_h),
            v2(hz, base_top),
            v2(-hz + back_t, base_top),
            v2(-hz + back_t - lean, back_h),
            v2(-hz - lean * 0.5, back_h),
            v2(-hz, leg_h),
        ];
        b.bevel_prism(side_frame(0.0), &poly, 2.0 * ix, 0.03);
    } else {
        b.block(v3(-ix, leg_h, -hz), v3(ix, base_top, hz));
        if s.chance(0.5) {
            b.bevel_block(v3(-ix, leg_h, -hz), v3(ix, back_h, -hz + back_t), 0.03);
        } else {
            b.block(v3(-ix, leg_h, -hz), v3(ix, back_h, -hz + back_t));
        }
    }
    // Seat cushions, each a chamfered prism across its seat width.
    let cushion =
        |b: &mut MeshBuilder, x0: f32, x1: f32, z0: f32, z1: f32, y0: f32, y1: f32, c: f32| {
            let profile = chamfered_rect(z1 - z0, y1 - y0, c);
            b.prism(
                side_frame((x0 + x1) * 0.5),
                &offset(&profile, v2((z0 + z1) * 0.5, (y0 + y1) * 0.5)),
                x1 - x0 - 0.01,
            );
        };
    let cw = 2.0 * ix / seats as f32;
    let round = s.f(0.02, 0.05);
    for i in 0..seats {
        let x0 = -ix + cw * i as f32;
        cushion(
            b,
            x0,
            x0 + cw,
            -hz + back_t,
            hz + 0.01,
            base_top,
            seat_h,
            round,
        );
    }
    if s.flag(0.5, "back_cushions") {
        for i in 0..seats {
            let x0 = -ix + cw * i as f32;
            let z0 = -hz + back_t - lean * 0.5;
            let xf = side_frame((x0 + x0 + cw) * 0.5);
            let profile = chamfered_rect(0.14, back_h - seat_h - 0.05, round);
            let angle = -(lean / (back_h - seat_h)).atan();
            let rot = Affine3A::from_rotation_translation(
                Quat::from_rotation_z(angle),
                v3(z0 + 0.07, (seat_h + back_h - 0.05) * 0.5, 0.0),
            );
            b.prism(xf * rot, &profile, cw - 0.02);
        }
    }
    match arm {
        0 => s.tag("armless"),
        1 => {
            s.tag("box_arms");
            let ah = seat_h + s.f(0.15, 0.25);
            for sx in [-1.0f32, 1.0] {
                let (x0, x1) = if sx < 0.0 { (-hx, -ix) } else { (ix, hx) };
                let profile = chamfered_rect(d, ah - leg_h, 0.04);
                b.prism(
                    side_frame((x0 + x1) * 0.5),
                    &offset(&profile, v2(0.0, (ah + leg_h) * 0.5)),
                    x1 - x0,
                );
            }
        }
        2 => {
            s.tag("rolled_arms");
            let ah = seat_h + s.f(0.15, 0.25);
            let roll = aw * 0.5;
            let mut poly = vec![v2(hz, leg_h), v2(hz, ah - roll)];
            for k in 1..4 {
                let t = std::f32::consts::FRAC_PI_2 * k as f32 / 4.0;
                poly.push(v2(hz - roll + roll * t.cos(), ah - roll + roll * t.sin()));
            }
            poly.extend([v2(hz - roll, ah), v2(-hz, ah), v2(-hz, leg_h)]);
            for sx in [-1.0f32, 1.0] {
                b.prism(side_frame(sx * (ix + aw * 0.5)), &poly, aw);
            }
        }
        _ => {
            s.tag("slim_arms");
            let ah = seat_h + s.f(0.12, 0.2);
            for sx in [-1.0f32, 1.0] {
                let (x0, x1) = if sx < 0.0 { (-hx, -ix) } else { (ix, hx) };
                b.block(v3(x0, leg_h, -hz), v3(x1, ah, hz));
            }
        }
    }
    if seats >= 2 && s.flag(0.15, "chaise") {
        let side = if s.chance(0.5) { -1.0 } else { 1.0 };
        let (x0, x1) = if side < 0.0 {
            (-ix, -ix + cw)
        } else {
            (ix - cw, ix)
        };
        let ext = s.f(0.5, 0.7);
        b.bevel_block(v3(x0, leg_h, hz), v3(x1, base_top, hz + ext), 0.02);
        cushion(b, x0, x1, hz + 0.01, hz + ext, base_top, seat_h, round);
    }
    if s.flag(0.3, "throw_pillows") {
        for sx in [-1.0f32, 1.0] {
            let x = sx * (ix - 0.15);
            let c = v3(x, seat_h + 0.18, -hz + back_t + 0.08);
            let xf = Affine3A::from_rotation_translation(
                Quat::from_rotation_x(-0.3) * Quat::from_rotation_z(sx * 0.2),
                c,
            );
            b.cuboid(xf, v3(0.36, 0.36, 0.1));
        }
    }
}
