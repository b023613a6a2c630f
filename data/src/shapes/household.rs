//! Household objects: lamp, mug, bottle. Mostly lathes (surfaces of revolution with few
//! sides), which weld a body's rings the way an artist models a turned object.

use glam::{Affine3A, Quat, Vec2, Vec3};

use super::primitives::{at, chamfered_rect, regular_polygon, v2, v3, MeshBuilder};
use super::sampler::Sampler;

/// Lamps: floor, table and desk lamps.
pub(crate) fn lamp(s: &mut Sampler, b: &mut MeshBuilder) {
    let h = s.f(0.4, 1.8);
    let shade_frac = s.key(0.12, 0.34);
    let sides = s.pick([6, 8, 10, 12]);
    let desk = h < 0.8 && s.chance(0.35);
    // Base.
    let base_r = if h > 1.0 {
        s.f(0.14, 0.22)
    } else {
        s.f(0.07, 0.13)
    };
    let base_h = match s.int(0, 3) {
        0 => {
            s.tag("disc_base");
            let t = s.f(0.02, 0.04);
            b.cylinder(at(Vec3::ZERO), base_r, t, sides);
            t
        }
        1 => {
            s.tag("dome_base");
            let t = s.f(0.03, 0.06);
            b.lathe(
                at(Vec3::ZERO),
                &[
                    v2(base_r, 0.0),
                    v2(base_r * 0.8, t * 0.6),
                    v2(base_r * 0.3, t),
                ],
                sides,
                0.0,
            );
            t
        }
        2 => {
            s.tag("square_base");
            let t = s.f(0.02, 0.05);
            b.block(v3(-base_r, 0.0, -base_r), v3(base_r, t, base_r));
            t
        }
        _ if h > 1.0 => {
            s.tag("tripod_base");
            let top = h * 0.3;
            for i in 0..3 {
                let a = std::f32::consts::TAU * i as f32 / 3.0;
                b.beam(
                    v3(base_r * 1.3 * a.cos(), 0.0, base_r * 1.3 * a.sin()),
                    v3(0.0, top, 0.0),
                    0.025,
                );
            }
            top
        }
        _ => {
            s.tag("vase_body");
            let bh = h * s.f(0.3, 0.45);
            let bulge = base_r * s.f(0.9, 1.3);
            b.lathe(
                at(Vec3::ZERO),
                &[
                    v2(base_r * 0.7, 0.0),
                    v2(bulge, bh * 0.35),
                    v2(bulge * 0.85, bh * 0.7),
                    v2(base_r * 0.3, bh),
                ],
                sides,
                0.0,
            );
            bh
        }
    };
    // At least about two grid bins thick once normalised to the lamp's height.
    let stem_r = h * s.f(0.009, 0.016);
    let shade_h = h * if desk { shade_frac * 0.5 } else { shade_frac };
    if desk {
        s.tag("desk_arm");
        let reach = s.f(0.15, 0.3);
        let elbow = v3(0.0, base_h + h * s.f(0.4, 0.55), -reach * 0.4);
        let head = v3(0.0, h - shade_h * 0.5, reach * 0.6);
        b.beam(v3(0.0, base_h, 0.0), elbow, stem_r * 2.0);
        b.beam(elbow, head, stem_r * 2.0);
        b.icosphere(at(elbow), stem_r * 2.2, 0);
        // The head points down and forward.
        let rot = Quat::from_rotation_x(std::f32::consts::PI * s.f(0.65, 0.85));
        let r = shade_h * s.f(0.6, 0.9);
        b.lathe(
            Affine3A::from_rotation_translation(rot, head),
            &[
                v2(stem_r * 2.0, 0.0),
                v2(r * 0.5, shade_h * 0.3),
                v2(r, shade_h),
            ],
            sides,
            0.0,
        );
        return;
    }
    let shade_bottom = h - shade_h;
    let stem_top = shade_bottom + shade_h * s.f(0.2, 0.6);
    if s.flag(0.3, "segmented_stem") {
        let k = s.int(2, 3);
        let seg = (stem_top - base_h) / k as f32;
        for i in 0..k {
            let y0 = base_h + seg * i as f32;
            b.cylinder(at(v3(0.0, y0, 0.0)), stem_r, seg, 6);
            if i > 0 {
                b.lathe(
                    at(v3(0.0, y0 - 0.015, 0.0)),
                    &[v2(stem_r * 1.8, 0.0), v2(stem_r * 1.8, 0.03)],
                    6,
                    0.0,
                );
            }
        }
    } else {
        b.cylinder(
            at(v3(0.0, base_h, 0.0)),
            stem_r,
            stem_top - base_h,
            s.pick([5, 6, 8]),
        );
    }
    let r_bot = if h > 1.0 {
        s.f(0.15, 0.25)
    } else {
        s.f(0.09, 0.17)
    };
    let xf = at(v3(0.0, shade_bottom, 0.0));
    let shade_sides = s.pick([sides, sides, 4, 6]);
    let phase = if shade_sides == 4 {
        std::f32::consts::FRAC_PI_4
    } else {
        0.0
    };
    match s.int(0, 3) {
        0 => {
            s.tag("drum_shade");
            b.lathe(
                xf,
                &[v2(r_bot, 0.0), v2(r_bot, shade_h)],
                shade_sides,
                phase,
            );
        }
        1 => {
            s.tag("tapered_shade");
            b.lathe(
                xf,
                &[v2(r_bot, 0.0), v2(r_bot * s.f(0.45, 0.7), shade_h)],
                shade_sides,
                phase,
            );
        }
        2 => {
            s.tag("cone_shade");
            b.lathe(
                xf,
                &[
                    v2(r_bot, 0.0),
                    v2(r_bot * 0.35, shade_h * 0.8),
                    v2(0.0, shade_h),
                ],
                shade_sides,
                phase,
            );
        }
        _ => {
            s.tag("dome_shade");
            let rings = s.int(2, 3);
            let mut profile = vec![v2(r_bot, 0.0)];
            for i in 1..=rings {
                let t = std::f32::consts::FRAC_PI_2 * i as f32 / rings as f32;
                let r = if i == rings { 0.0 } else { r_bot * t.cos() };
                profile.push(v2(r, shade_h * t.sin()));
            }
            b.lathe(xf, &profile, sides, 0.0);
        }
    }
    if s.flag(0.3, "finial") {
        b.icosphere(at(v3(0.0, h + 0.015, 0.0)), 0.015, 0);
    }
}

/// Mugs and cups.
pub(crate) fn mug(s: &mut Sampler, b: &mut MeshBuilder) {
    let r = s.f(0.035, 0.05);
    let h = r * 2.0 * s.key(0.7, 1.6);
    let wall = r * s.f(0.1, 0.18);
    let floor = h * s.f(0.06, 0.12);
    let sides = s.pick([8, 8, 10, 12]);
    let (r_bot, r_top, bulge) = match s.int(0, 3) {
        0 => {
            s.tag("straight");
            (r, r, None)
        }
        1 => {
            s.tag("tapered");
            (r * s.f(0.7, 0.85), r, None)
        }
        2 => {
            s.tag("barrel");
            (r * 0.85, r * 0.88, Some(r))
        }
        _ => {
            s.tag("flared_lip");
            (r * 0.8, r * 1.15, Some(r * 0.85))
        }
    };
    let mut profile = vec![v2(r_bot, 0.0)];
    if s.flag(0.35, "foot_ring") {
        profile = vec![v2(r_bot * 0.85, 0.0), v2(r_bot, floor * 0.6)];
    }
    if let Some(m) = bulge {
        profile.push(v2(m, h * 0.5));
    }
    profile.push(v2(r_top, h));
    profile.push(v2(r_top - wall, h));
    if let Some(m) = bulge {
        profile.push(v2(m - wall, h * 0.5));
    }
    profile.push(v2(r_bot - wall, floor));
    profile.push(v2(0.0, floor));
    b.lathe(at(Vec3::ZERO), &profile, sides, 0.0);

    // Handle on +X, its ends sunk into the wall so it reads as attached.
    let ht = s.f(0.008, 0.014);
    let sec = if s.chance(0.5) {
        chamfered_rect(ht, ht * 1.6, 0.0)
    } else {
        regular_polygon(6, ht * 0.8, 0.0)
    };
    let y0 = h * s.f(0.15, 0.3);
    let y1 = h * s.f(0.7, 0.85);
    let x_wall = (r_bot + r_top) * 0.5 - wall * 0.5;
    let reach = s.f(0.02, 0.035);
    let path: Vec<Vec3> = match s.int(0, 2) {
        0 => {
            s.tag("c_handle");
            let n = s.int(4, 6);
            let (cy, ry) = ((y0 + y1) * 0.5, (y1 - y0) * 0.5);
            (0..=n)
                .map(|i| {
                    let t =
                        -std::f32::consts::FRAC_PI_2 + std::f32::consts::PI * i as f32 / n as f32;
                    v3(x_wall + (reach + wall) * t.cos(), cy + ry * t.sin(), 0.0)
                })
                .collect()
        }
        1 => {
            s.tag("d_handle");
            vec![
                v3(x_wall, y1, 0.0),
                v3(x_wall + reach + wall, y1, 0.0),
                v3(x_wall + reach + wall, y0 + (y1 - y0) * 0.2, 0.0),
                v3(x_wall, y0, 0.0),
            ]
        }
        _ => {
            s.tag("angular_handle");
            vec![
                v3(x_wall, y1, 0.0),
                v3(x_wall + reach + wall, y1 + 0.005, 0.0),
                v3(x_wall + reach * 0.6 + wall, y0, 0.0),
                v3(x_wall, y0, 0.0),
            ]
        }
    };
    b.sweep(&path, &sec, Vec3::Z, false);
    if s.flag(0.2, "saucer") {
        let sr = r * s.f(1.6, 2.0);
        b.lathe(
            at(v3(0.0, -0.008, 0.0)),
            &[
                v2(sr * 0.6, 0.0),
                v2(sr, 0.01),
                v2(sr * 0.9, 0.012),
                v2(0.0, 0.008),
            ],
            sides,
            0.0,
        );
    }
}

/// Bottles and jugs.
pub(crate) fn bottle(s: &mut Sampler, b: &mut MeshBuilder) {
    let r = s.f(0.03, 0.06);
    let neck_frac = s.key(0.15, 0.45);
    let h = r * s.f(4.0, 7.0);
    let style = s.int(0, 4);
    let (sides, phase) = match style {
        3 => (4, std::f32::consts::FRAC_PI_4),
        _ => (s.pick([6, 8, 10, 12]), 0.0),
    };
    let neck_r = r * s.f(0.25, 0.45);
    let body_top = h * (1.0 - neck_frac);
    let mut profile: Vec<Vec2> = Vec::with_capacity(10);
    if s.flag(0.4, "punt_base") {
        profile.push(v2(r * 0.9, 0.0));
        profile.push(v2(r, h * 0.02));
    } else {
        profile.push(v2(r, 0.0));
    }
    match style {
        0 => {
            s.tag("round_shoulder");
            profile.push(v2(r, body_top * 0.85));
            profile.push(v2(r * 0.8, body_top));
            profile.push(v2(neck_r * 1.2, body_top + (h - body_top) * 0.25));
        }
        1 => {
            s.tag("long_neck");
            profile.push(v2(r, body_top * 0.9));
            profile.push(v2(neck_r * 1.1, body_top + (h - body_top) * 0.15));
        }
        2 => {
            s.tag("potion");
            // A sphere-like body: rings on a circle of radius r centred at r.
            let rr = r * 1.3;
            profile.clear();
            profile.push(v2(rr * 0.5, 0.0));
            for i in 1..4 {
                let t = -std::f32::consts::FRAC_PI_2 + std::f32::consts::PI * i as f32 / 4.0;
                profile.push(v2(rr * t.cos(), rr + rr * t.sin()));
            }
            profile.push(v2(neck_r, 2.0 * rr));
        }
        3 => {
            s.tag("square_flask");
            profile.push(v2(r * 1.2, body_top * 0.9));
            profile.push(v2(neck_r * 1.4, body_top));
        }
        _ => {
            s.tag("jug");
            profile.push(v2(r * 1.1, body_top * 0.5));
            profile.push(v2(r * 0.9, body_top * 0.85));
            profile.push(v2(neck_r * 1.3, body_top));
        }
    }
    let neck_base = profile.last().map_or(body_top, |p| p.y);
    let neck_len = if style == 2 {
        (h - body_top) * 0.5
    } else {
        h - body_top
    };
    let top = neck_base.max(body_top) + neck_len;
    let lip = s.flag(0.5, "lip_ring");
    if lip {
        profile.push(v2(neck_r, top - 0.012));
        profile.push(v2(neck_r * 1.25, top - 0.01));
        profile.push(v2(neck_r * 1.25, top));
    } else {
        profile.push(v2(neck_r, top));
    }
    if s.flag(0.3, "open_mouth") {
        let inner = neck_r * 0.7;
        profile.push(v2(inner, top));
        profile.push(v2(inner, top - (h - body_top) * 0.5));
        profile.push(v2(0.0, top - (h - body_top) * 0.5));
    }
    b.lathe(at(Vec3::ZERO), &profile, sides, phase);
    match s.int(0, 2) {
        0 => {
            s.tag("screw_cap");
            b.cylinder(
                at(v3(0.0, top - 0.005, 0.0)),
                neck_r * 1.35,
                s.f(0.012, 0.025),
                sides.min(8),
            );
        }
        1 => {
            s.tag("cork");
            b.frustum(
                at(v3(0.0, top - 0.01, 0.0)),
                neck_r * 0.8,
                neck_r * 1.05,
                s.f(0.015, 0.03),
                6,
            );
        }
        _ => {}
    }
    if style == 4 && s.flag(0.7, "jug_handle") {
        let sec = chamfered_rect(0.012, 0.02, 0.0);
        let path = [
            v3(neck_r * 1.1, top - (h - body_top) * 0.4, 0.0),
            v3(r * 1.5, top - (h - body_top) * 0.4, 0.0),
            v3(r * 1.5, body_top * 0.6, 0.0),
            v3(r * 1.0, body_top * 0.45, 0.0),
        ];
        b.sweep(&path, &sec, Vec3::Z, false);
    }
    if style <= 1 && s.flag(0.25, "label_band") {
        let y = body_top * s.f(0.3, 0.5);
        let lr = r * 1.03;
        let xf = Affine3A::from_translation(v3(0.0, y, 0.0));
        b.lathe(xf, &[v2(lr, 0.0), v2(lr, body_top * 0.25)], sides, phase);
    }
}
