//! Vehicles: airplane, car, rocket.

use glam::{Affine3A, Quat, Vec2, Vec3};

use super::primitives::{at, at_rot_y, plan_frame, side_frame, v2, v3, MeshBuilder};
use super::sampler::Sampler;

/// A placement whose local +Y runs along world +Z (a lathe's axis pointing forward).
fn forward(p: Vec3) -> Affine3A {
    Affine3A::from_rotation_translation(Quat::from_rotation_x(std::f32::consts::FRAC_PI_2), p)
}

/// Mirror across the YZ plane (the left copy of a right-hand part).
fn mirror_x() -> Affine3A {
    Affine3A::from_scale(v3(-1.0, 1.0, 1.0))
}

/// Airplanes. Nose towards +Z.
pub(crate) fn airplane(s: &mut Sampler, b: &mut MeshBuilder) {
    let l = 1.0f32;
    let span = s.key(0.6, 1.4) * l;
    let r = s.f(0.04, 0.075) * l;
    let sides = s.pick([6, 8, 8]);
    let prop = s.flag(0.25, "propeller");
    let pointed = !prop && s.flag(0.35, "pointed_nose");
    // Fuselage: lathe from the tail (y = 0) to the nose (y = l), along +Z.
    let mut profile = vec![
        v2(r * s.f(0.1, 0.3), 0.0),
        v2(r * 0.65, l * 0.12),
        v2(r, l * s.f(0.25, 0.35)),
    ];
    if pointed {
        profile.extend([v2(r, l * 0.72), v2(r * 0.55, l * 0.9), v2(0.0, l)]);
    } else if prop {
        profile.extend([v2(r, l * 0.85), v2(r * 0.7, l * 0.97)]);
    } else {
        profile.extend([
            v2(r, l * 0.8),
            v2(r * 0.8, l * 0.92),
            v2(r * 0.35, l * 0.985),
            v2(0.0, l),
        ]);
    }
    b.lathe(forward(v3(0.0, 0.0, -l * 0.5)), &profile, sides, 0.0);
    if prop {
        let nz = l * 0.47;
        b.frustum(forward(v3(0.0, 0.0, nz)), r * 0.55, 0.0, l * 0.06, 6);
        let blades = s.int(2, 4);
        for i in 0..blades {
            let a = std::f32::consts::TAU * i as f32 / blades as f32;
            let xf = Affine3A::from_rotation_translation(
                Quat::from_rotation_z(a),
                v3(0.0, 0.0, nz + l * 0.02),
            );
            b.cuboid(
                xf * at(v3(0.0, span * 0.08, 0.0)),
                v3(l * 0.03, span * 0.16, l * 0.008),
            );
        }
    }

    // Wings.
    let wing_style = s.int(0, 2);
    let (cr, ct, sweep) = match wing_style {
        0 => {
            s.tag("straight_wing");
            let cr = s.f(0.12, 0.2) * l;
            (cr, cr * s.f(0.6, 1.0), s.f(0.0, 0.05) * l)
        }
        1 => {
            s.tag("swept_wing");
            let cr = s.f(0.15, 0.25) * l;
            (cr, cr * s.f(0.25, 0.5), s.f(0.12, 0.3) * l)
        }
        _ => {
            s.tag("delta_wing");
            let cr = s.f(0.35, 0.5) * l;
            (cr, cr * s.f(0.05, 0.15), cr * s.f(0.75, 0.95))
        }
    };
    let mount = match s.int(0, 2) {
        0 => {
            s.tag("low_wing");
            -r * 0.6
        }
        1 => {
            s.tag("mid_wing");
            0.0
        }
        _ => {
            s.tag("high_wing");
            r * 0.7
        }
    };
    let zle = if wing_style == 2 {
        -l * 0.05
    } else {
        l * s.f(0.05, 0.18)
    } + cr * 0.5;
    let half = span * 0.5;
    // At least about two grid bins once normalised to the longer of length and span.
    let wt = s.f(0.018, 0.028) * l.max(span);
    let dihedral = s.f(-0.03, 0.1);
    let right = [
        v2(0.0, zle),
        v2(half, zle - sweep),
        v2(half, zle - sweep - ct),
        v2(0.0, zle - cr),
    ];
    if s.flag(0.4, "one_piece_wing") && dihedral.abs() < 0.05 {
        let poly = [
            v2(0.0, zle),
            v2(half, zle - sweep),
            v2(half, zle - sweep - ct),
            v2(0.0, zle - cr),
            v2(-half, zle - sweep - ct),
            v2(-half, zle - sweep),
        ];
        b.prism(plan_frame(mount), &poly, wt);
    } else {
        let xf = at(v3(0.0, mount, 0.0)) * Affine3A::from_rotation_z(dihedral) * plan_frame(0.0);
        b.prism(xf, &right, wt);
        b.prism(mirror_x() * xf, &right, wt);
    }
    let tip_y = mount + half * dihedral;
    if wing_style != 2 && s.flag(0.2, "winglets") {
        let wl = [
            v2(zle - sweep - ct, 0.0),
            v2(zle - sweep, 0.0),
            v2(zle - sweep - ct * 0.4, ct * 0.6),
            v2(zle - sweep - ct, ct * 0.6),
        ];
        for m in [Affine3A::IDENTITY, mirror_x()] {
            b.prism(m * side_frame(half) * at(v3(0.0, tip_y, 0.0)), &wl, wt);
        }
    }

    // Tail.
    let tail_z = -l * 0.5;
    let fin_h = s.f(0.1, 0.18) * l;
    let fin_c = s.f(0.1, 0.18) * l;
    let fin = |b: &mut MeshBuilder, x: f32, y0: f32, h: f32, tilt: f32| {
        let poly = [
            v2(tail_z + l * 0.02, y0),
            v2(tail_z + l * 0.02 + fin_c, y0),
            v2(tail_z + l * 0.02 + fin_c * 0.45, y0 + h),
            v2(tail_z + l * 0.01, y0 + h),
        ];
        let xf = at(v3(x, 0.0, 0.0)) * Affine3A::from_rotation_z(tilt) * side_frame(0.0);
        b.prism(xf, &poly, wt * 0.8);
    };
    let stab = |b: &mut MeshBuilder, y: f32, half_span: f32| {
        let c = fin_c * 0.9;
        let poly = [
            v2(0.0, tail_z + l * 0.02 + c),
            v2(half_span, tail_z + l * 0.02 + c * 0.45),
            v2(half_span, tail_z + l * 0.02),
            v2(0.0, tail_z + l * 0.02),
        ];
        b.prism(plan_frame(y), &poly, wt * 0.8);
        b.prism(mirror_x() * plan_frame(y), &poly, wt * 0.8);
    };
    let stab_half = span * s.f(0.15, 0.22);
    match if wing_style == 2 {
        s.int(3, 4)
    } else {
        s.int(0, 4)
    } {
        0 | 1 => {
            s.tag("conventional_tail");
            fin(b, 0.0, r * 0.4, fin_h, 0.0);
            stab(b, r * 0.1, stab_half);
        }
        2 => {
            s.tag("t_tail");
            fin(b, 0.0, r * 0.4, fin_h, 0.0);
            stab(b, r * 0.4 + fin_h, stab_half * 0.8);
        }
        3 => {
            s.tag("twin_fins");
            stab(b, r * 0.1, stab_half);
            for sx in [-1.0f32, 1.0] {
                fin(b, sx * stab_half * 0.9, r * 0.1, fin_h * 0.8, 0.0);
            }
        }
        _ => {
            if s.chance(0.5) {
                s.tag("v_tail");
                for sx in [-1.0f32, 1.0] {
                    fin(b, sx * r * 0.3, r * 0.3, fin_h, -sx * 0.6);
                }
            } else {
                s.tag("single_fin");
                fin(b, 0.0, r * 0.4, fin_h * 1.2, 0.0);
            }
        }
    }

    // Engines.
    if !prop {
        let er = s.f(0.025, 0.045) * l;
        let el = s.f(0.12, 0.2) * l;
        let nacelle = |b: &mut MeshBuilder, p: Vec3| {
            let profile = [v2(er * 0.6, 0.0), v2(er, el * 0.3), v2(er * 0.85, el)];
            b.lathe(forward(p - v3(0.0, 0.0, el * 0.5)), &profile, 6, 0.0);
        };
        let wing_z = |x: f32| zle - sweep * (x / half) - cr * 0.3 * (1.0 - x / half);
        match [0, 0, 1, 2, 3][s.int(0, 4) as usize] {
            0 => {
                s.tag("two_wing_engines");
                let x = half * s.f(0.3, 0.4);
                for sx in [-1.0f32, 1.0] {
                    let p = v3(
                        sx * x,
                        mount + x * dihedral - er * 1.4,
                        wing_z(x) + el * 0.25,
                    );
                    nacelle(b, p);
                    b.block(
                        v3(sx * x - 0.004, p.y, p.z - el * 0.3),
                        v3(sx * x + 0.004, p.y + er * 1.4, p.z + el * 0.1),
                    );
                }
            }
            1 => {
                s.tag("four_wing_engines");
                for f in [0.28f32, 0.55] {
                    let x = half * f;
                    for sx in [-1.0f32, 1.0] {
                        nacelle(
                            b,
                            v3(
                                sx * x,
                                mount + x * dihedral - er * 1.3,
                                wing_z(x) + el * 0.25,
                            ),
                        );
                    }
                }
            }
            2 => {
                s.tag("rear_engines");
                for sx in [-1.0f32, 1.0] {
                    nacelle(b, v3(sx * (r + er * 1.1), r * 0.4, tail_z + l * 0.25));
                }
            }
            _ => s.tag("no_engines"),
        }
    }
    if s.flag(0.3, "landing_gear") {
        let wr = r * 0.35;
        for (x, z) in [
            (0.0, l * 0.35),
            (-r * 1.2, zle - cr * 0.6),
            (r * 1.2, zle - cr * 0.6),
        ] {
            let top = v3(x, -r * 0.5, z);
            let hub = v3(x, -r - wr * 1.5, z);
            b.beam(top, hub, wr * 0.3);
            b.rod(
                hub - v3(wr * 0.4, 0.0, 0.0),
                hub + v3(wr * 0.4, 0.0, 0.0),
                wr,
                6,
            );
        }
    }
    if pointed && s.flag(0.5, "canopy") {
        let xf = Affine3A::from_scale_rotation_translation(
            v3(r * 0.6, r * 0.5, l * 0.1),
            Quat::IDENTITY,
            v3(0.0, r * 0.7, l * 0.22),
        );
        b.uv_sphere(xf, 1.0, 6, 3);
    }
}

/// Cars. Front towards +Z.
pub(crate) fn car(s: &mut Sampler, b: &mut MeshBuilder) {
    let l = s.f(3.6, 5.0);
    let ratio = s.key(0.24, 0.5);
    let h = l * ratio;
    let w = s.f(1.6, 1.95);
    let wr = s.f(0.28, 0.4);
    let c = wr * s.f(0.6, 1.0);
    let y1 = c + (h - c) * s.f(0.42, 0.55);
    let (fz, rz) = (l * 0.5, -l * 0.5);
    let style = if ratio < 0.31 {
        [0, 1, 6][s.int(0, 2) as usize]
    } else if ratio > 0.38 {
        [3, 4, 5][s.int(0, 2) as usize]
    } else {
        s.int(0, 6)
    };
    let nose = s.f(0.05, 0.15) * (y1 - c);
    let mut p: Vec<Vec2> = vec![v2(rz, c), v2(fz, c), v2(fz, y1 - nose), v2(fz - 0.15, y1)];
    match style {
        0 => {
            s.tag("sedan");
            p.extend([
                v2(l * 0.2, y1),
                v2(l * 0.02, h),
                v2(-l * 0.22, h),
                v2(-l * 0.36, y1 + 0.05),
                v2(rz, y1),
            ]);
        }
        1 => {
            s.tag("hatchback");
            p.extend([
                v2(l * 0.22, y1),
                v2(l * 0.03, h),
                v2(-l * 0.36, h * 0.98),
                v2(rz, y1 + (h - y1) * 0.35),
            ]);
        }
        2 => {
            s.tag("wagon");
            p.extend([
                v2(l * 0.2, y1),
                v2(l * 0.02, h),
                v2(-l * 0.46, h * 0.99),
                v2(rz, y1 + (h - y1) * 0.7),
            ]);
        }
        3 => {
            s.tag("pickup");
            p.extend([
                v2(l * 0.18, y1),
                v2(l * 0.08, h),
                v2(-l * 0.12, h),
                v2(-l * 0.14, y1),
                v2(rz, y1),
            ]);
        }
        4 => {
            s.tag("van");
            p.extend([
                v2(l * 0.42, y1 + (h - y1) * 0.2),
                v2(l * 0.3, h),
                v2(rz + 0.05, h),
                v2(rz, h - 0.1),
            ]);
        }
        5 => {
            s.tag("suv");
            p.extend([
                v2(l * 0.25, y1),
                v2(l * 0.1, h),
                v2(-l * 0.44, h),
                v2(rz, h - (h - y1) * 0.2),
            ]);
        }
        _ => {
            s.tag("coupe");
            p.extend([
                v2(l * 0.12, y1),
                v2(-l * 0.05, h),
                v2(-l * 0.2, h),
                v2(-l * 0.4, y1 + 0.06),
                v2(rz, y1 + 0.04),
            ]);
        }
    }
    let bevel = s.f(0.04, 0.12);
    if style != 4 && s.flag(0.35, "two_piece_body") {
        // Lower body and a narrower greenhouse as separate parts.
        let lower = [
            v2(rz, c),
            v2(fz, c),
            v2(fz, y1 - nose),
            v2(fz - 0.15, y1),
            v2(rz, y1),
        ];
        b.bevel_prism(side_frame(0.0), &lower, w, bevel);
        // The greenhouse: the profile's points between the windshield base and the rear,
        // closed along the beltline.
        let mut cabin: Vec<Vec2> = p
            .get(4..p.len() - 1)
            .map(<[Vec2]>::to_vec)
            .unwrap_or_default();
        if let (Some(&f), Some(&r)) = (cabin.first(), cabin.last()) {
            cabin.push(v2(r.x, y1 - 0.02));
            cabin.push(v2(f.x, y1 - 0.02));
        }
        if cabin.len() >= 4 {
            b.bevel_prism(side_frame(0.0), &cabin, w * s.f(0.8, 0.92), bevel);
        }
    } else {
        b.bevel_prism(side_frame(0.0), &p, w, bevel);
    }
    // Wheels: low-sided cylinders along X.
    let sides = s.pick([6, 6, 8, 8, 10]);
    let tw = s.f(0.18, 0.28);
    let base = l * s.f(0.3, 0.36);
    let mut axles = vec![base, -base];
    if (style == 3 || style == 4) && s.flag(0.2, "dual_rear_axle") {
        axles.push(-base + wr * 2.2);
    }
    let hubcaps = s.flag(0.2, "hubcaps");
    for &z in &axles {
        for sx in [-1.0f32, 1.0] {
            let x_out = sx * (w * 0.5 + tw * 0.25);
            let x_in = x_out - sx * tw;
            b.rod(v3(x_in, wr, z), v3(x_out, wr, z), wr, sides);
            if hubcaps {
                b.rod(v3(x_out, wr, z), v3(x_out + sx * 0.04, wr, z), wr * 0.5, 5);
            }
        }
    }
    if s.flag(0.4, "headlights") {
        for sx in [-1.0f32, 1.0] {
            let x = sx * w * 0.32;
            b.block(
                v3(x - 0.15, y1 - nose - 0.14, fz - 0.02),
                v3(x + 0.15, y1 - nose - 0.02, fz + 0.03),
            );
        }
    }
    if s.flag(0.35, "bumpers") {
        b.block(
            v3(-w * 0.48, c - 0.02, fz - 0.1),
            v3(w * 0.48, c + 0.14, fz + 0.08),
        );
        b.block(
            v3(-w * 0.48, c - 0.02, rz - 0.08),
            v3(w * 0.48, c + 0.14, rz + 0.1),
        );
    }
    if matches!(style, 0 | 1 | 6) && s.flag(0.2, "spoiler") {
        let top = p.last().map_or(y1, |q| q.y) + 0.18;
        b.block(
            v3(-w * 0.45, top, rz + 0.05),
            v3(w * 0.45, top + 0.04, rz + 0.35),
        );
        for sx in [-1.0f32, 1.0] {
            b.block(
                v3(sx * w * 0.3 - 0.03, top - 0.2, rz + 0.15),
                v3(sx * w * 0.3 + 0.03, top, rz + 0.25),
            );
        }
    }
    if matches!(style, 2 | 4 | 5) && s.flag(0.25, "roof_rack") {
        for sx in [-1.0f32, 1.0] {
            b.block(
                v3(sx * w * 0.38 - 0.03, h, -l * 0.3),
                v3(sx * w * 0.38 + 0.03, h + 0.07, l * 0.05),
            );
        }
    }
    if s.flag(0.3, "mirrors") {
        let z = if style == 4 { l * 0.38 } else { l * 0.18 };
        for sx in [-1.0f32, 1.0] {
            let x = sx * (w * 0.5 + 0.08);
            b.block(
                v3(x - 0.08, y1 + 0.05, z - 0.05),
                v3(x + 0.08, y1 + 0.17, z + 0.05),
            );
        }
    }
}

/// Rockets. Nose up (+Y).
pub(crate) fn rocket(s: &mut Sampler, b: &mut MeshBuilder) {
    let r = 0.5f32;
    // The key is the diameter-to-length ratio: it moves normalised coordinates directly.
    let slender = 1.0 / s.key(0.09, 0.25);
    let len = 2.0 * r * slender;
    let sides = s.pick([6, 6, 8, 8]);
    let stages = s.int(1, 3);
    let nose_len = r * s.f(1.5, 3.5);
    let body_len = len - nose_len;
    let mut profile: Vec<Vec2> = vec![v2(r, 0.0)];
    let mut radius = r;
    let stage_len = body_len / stages as f32;
    for i in 1..stages {
        let y = stage_len * i as f32;
        let next = radius * s.f(0.6, 0.9);
        if s.chance(0.5) {
            profile.push(v2(radius, y));
            profile.push(v2(next, y + r * 0.3));
        } else {
            profile.push(v2(radius, y));
            profile.push(v2(next, y));
        }
        radius = next;
    }
    profile.push(v2(radius, body_len));
    match s.int(0, 3) {
        0 => {
            s.tag("cone_nose");
            profile.push(v2(0.0, len));
        }
        1 => {
            s.tag("ogive_nose");
            profile.push(v2(radius * 0.8, body_len + nose_len * 0.4));
            profile.push(v2(radius * 0.45, body_len + nose_len * 0.75));
            profile.push(v2(0.0, len));
        }
        2 => {
            s.tag("round_nose");
            for k in 1..=3 {
                let t = std::f32::consts::FRAC_PI_2 * k as f32 / 3.0;
                let rr = if k == 3 { 0.0 } else { radius * t.cos() };
                profile.push(v2(rr, body_len + nose_len * 0.6 * t.sin()));
            }
        }
        _ => {
            s.tag("capsule_nose");
            profile.push(v2(radius * 0.9, body_len + nose_len * 0.1));
            profile.push(v2(radius * 0.35, body_len + nose_len * 0.7));
            profile.push(v2(radius * 0.3, body_len + nose_len * 0.7));
            profile.push(v2(radius * 0.1, len));
        }
    }
    b.lathe(at(Vec3::ZERO), &profile, sides, 0.0);

    // Nozzles below the body.
    let nh = r * s.f(0.4, 0.8);
    if s.flag(0.35, "engine_cluster") {
        let k = s.int(3, 5);
        for i in 0..k {
            let a = std::f32::consts::TAU * i as f32 / k as f32;
            let p = v3(r * 0.5 * a.cos(), -nh, r * 0.5 * a.sin());
            b.frustum(at(p), r * 0.3, r * 0.18, nh, 6);
        }
    } else {
        b.frustum(
            at(v3(0.0, -nh, 0.0)),
            r * s.f(0.6, 0.9),
            r * 0.35,
            nh,
            sides.min(8),
        );
    }

    // Fins.
    let n = s.pick([3, 4, 4, 6]);
    let fin_span = r * s.f(0.6, 1.4);
    let root = body_len * s.f(0.12, 0.25);
    let fin_poly: Vec<Vec2> = match s.int(0, 2) {
        0 => {
            s.tag("trapezoid_fins");
            vec![
                v2(r * 0.9, 0.0),
                v2(r + fin_span, -nh * 0.5),
                v2(r + fin_span, root * 0.3),
                v2(r * 0.9, root),
            ]
        }
        1 => {
            s.tag("delta_fins");
            vec![
                v2(r * 0.9, 0.0),
                v2(r + fin_span, -nh * 0.6),
                v2(r * 0.9, root * 1.2),
            ]
        }
        _ => {
            s.tag("swept_fins");
            vec![
                v2(r * 0.9, root * 0.2),
                v2(r + fin_span, -nh * 0.8),
                v2(r + fin_span, -nh * 0.8 + root * 0.35),
                v2(r * 0.9, root),
            ]
        }
    };
    // Fins at least about two grid bins thick once normalised to the rocket's length.
    let ft = (r * s.f(0.06, 0.12)).max(len * 0.018);
    let phase = s.f(0.0, std::f32::consts::PI);
    for i in 0..n {
        let a = phase + std::f32::consts::TAU * i as f32 / n as f32;
        b.prism(at_rot_y(Vec3::ZERO, a), &fin_poly, ft);
    }
    if stages >= 2 && s.flag(0.2, "canards") {
        let y = body_len * 0.75;
        let rr = profile.iter().rfind(|p| p.y <= y).map_or(r, |p| p.x);
        let small = [
            v2(rr * 0.9, y),
            v2(rr + fin_span * 0.4, y - r * 0.2),
            v2(rr * 0.9, y + r * 0.8),
        ];
        for i in 0..n.min(4) {
            let a = phase
                + std::f32::consts::FRAC_PI_4
                + std::f32::consts::TAU * i as f32 / n.min(4) as f32;
            b.prism(at_rot_y(Vec3::ZERO, a), &small, ft * 0.7);
        }
    }
    if s.flag(0.3, "boosters") {
        let k = s.pick([2, 4]);
        let br = r * s.f(0.3, 0.45);
        let bl = body_len * s.f(0.4, 0.7);
        for i in 0..k {
            let a =
                phase + std::f32::consts::FRAC_PI_4 + std::f32::consts::TAU * i as f32 / k as f32;
            let c = v3((r + br) * a.cos(), 0.0, (r + br) * a.sin());
            b.lathe(
                at(c),
                &[v2(br, 0.0), v2(br, bl), v2(0.0, bl + br * 2.5)],
                6,
                0.0,
            );
            b.frustum(
                at(c - v3(0.0, nh * 0.6, 0.0)),
                br * 0.8,
                br * 0.4,
                nh * 0.6,
                6,
            );
        }
    } else if s.flag(0.2, "landing_legs") {
        let k = s.pick([3, 4]);
        for i in 0..k {
            let a = phase
                + std::f32::consts::PI / k as f32
                + std::f32::consts::TAU * i as f32 / k as f32;
            let dir = v3(a.cos(), 0.0, a.sin());
            let foot = dir * r * 2.2 - v3(0.0, nh * 1.2, 0.0);
            b.beam(dir * r * 0.9 + v3(0.0, body_len * 0.2, 0.0), foot, r * 0.12);
            b.cylinder(at(foot - v3(0.0, r * 0.05, 0.0)), r * 0.2, r * 0.08, 6);
        }
    }
    if s.flag(0.2, "windows") {
        let y = body_len * s.f(0.75, 0.9);
        let rr = profile.iter().rfind(|p| p.y <= y).map_or(r, |p| p.x);
        for k in 0..s.int(1, 3) {
            let yy = y - k as f32 * r * 0.5;
            b.rod(
                v3(0.0, yy, rr * 0.8),
                v3(0.0, yy, rr + len * 0.02),
                r * 0.18,
                6,
            );
        }
    }
}
