//! Small software renderer for the tabletop scene.
//!
//! Draws orthographic pictures (top, side, front) of a list of posed
//! primitives with [`tiny_skia`], so a person can see what happened in an
//! episode, and writes them as PNG.
//!
//! Method: every primitive is turned into a few flat 2D polygons (visible
//! cuboid faces, cylinder body + visible cap, ball / capsule silhouettes),
//! each with a Lambert shade from a fixed light and a depth key; polygons are
//! painted far-to-near (painter's algorithm) with a thin darker outline. The
//! workspace box is mapped to the image with a fixed scale per view and image
//! size, so frames of an episode line up. In the top view every item also
//! casts a soft shadow onto the table (offset by its height) and lower
//! surfaces are drawn slightly darker, which makes heights readable from
//! above.
//!
//! World frame: z up, metres, table top at z = 0, robot base at the origin.

use crate::prelude::*;
use nalgebra::{Isometry3, Point3, Vector3};
use tiny_skia::{Color, FillRule, Paint, PathBuilder, Pixmap, PixmapPaint, Rect, Stroke, Transform};

/// A primitive solid to draw, posed in the world.
#[derive(Clone, Debug)]
pub struct Drawable {
    /// Shape in its local frame.
    pub shape: Primitive,
    /// Pose of the local frame in the world.
    pub pose: Isometry3<f32>,
    /// Base colour (before shading).
    pub rgb: [u8; 3],
}

/// Shape of a [`Drawable`], expressed in its local frame (metres).
#[derive(Clone, Copy, Debug)]
pub enum Primitive {
    /// Box centred on the local origin with the given half extents.
    Cuboid {
        /// Half extents along local x, y, z.
        half: [f32; 3],
    },
    /// Cylinder centred on the local origin; its axis is local z.
    Cylinder {
        /// Radius.
        radius: f32,
        /// Half of the length along local z.
        half_height: f32,
    },
    /// Sphere centred on the local origin.
    Ball {
        /// Radius.
        radius: f32,
    },
    /// Capsule: segment `a`–`b` (local frame) swept by a sphere of `radius`.
    Capsule {
        /// First segment end, local frame.
        a: [f32; 3],
        /// Second segment end, local frame.
        b: [f32; 3],
        /// Radius.
        radius: f32,
    },
}

/// Which orthographic camera to use.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum View {
    /// From above, looking down −z: x to the right, y up in the image.
    Top,
    /// From the −y side looking toward +y: x to the right, z up.
    Side,
    /// From far +x looking along −x (toward the robot): y to the right, z up.
    Front,
}

/// Size of an image in pixels.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Canvas {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
}

/// Workspace box mapped into every view: x range (m).
pub const WORKSPACE_X: [f32; 2] = [-0.1, 0.6];
/// Workspace box mapped into every view: y range (m).
pub const WORKSPACE_Y: [f32; 2] = [-0.4, 0.4];
/// Workspace box mapped into every view: z range (m); a little below the
/// table is shown in the side/front views.
pub const WORKSPACE_Z: [f32; 2] = [-0.05, 0.5];
/// Margin (m) kept around the workspace box in every view.
pub const MARGIN_M: f32 = 0.03;

/// Sky (background above the table) colour of the side and front views.
const SKY_RGB: [u8; 3] = [226, 232, 240];
/// Colour of a strip band when the caller gave none for that frame.
const DEFAULT_BAND_RGB: [u8; 3] = [128, 128, 128];
/// Largest image side this module will allocate (pixels).
const MAX_SIDE: u32 = 16_384;

// ---------------------------------------------------------------------------
// Camera / projection
// ---------------------------------------------------------------------------

/// Camera basis: view direction `d` (from camera into the scene), image
/// right `r` and image up `u`, with r × u = −d.
fn basis(view: View) -> (Vector3<f32>, Vector3<f32>, Vector3<f32>) {
    match view {
        View::Top => (Vector3::new(0.0, 0.0, -1.0), Vector3::x(), Vector3::y()),
        View::Side => (Vector3::y(), Vector3::x(), Vector3::z()),
        View::Front => (Vector3::new(-1.0, 0.0, 0.0), Vector3::y(), Vector3::z()),
    }
}

/// World ranges shown horizontally and vertically in a view.
fn view_ranges(view: View) -> ([f32; 2], [f32; 2]) {
    match view {
        View::Top => (WORKSPACE_X, WORKSPACE_Y),
        View::Side => (WORKSPACE_X, WORKSPACE_Z),
        View::Front => (WORKSPACE_Y, WORKSPACE_Z),
    }
}

/// Depth range (along the view direction) used for the depth cue: values at
/// the first end are nearest.
fn depth_range(view: View) -> [f32; 2] {
    match view {
        View::Top => [-0.3, 0.0],                          // depth = −z
        View::Side => [WORKSPACE_Y[0], WORKSPACE_Y[1]],    // depth = y
        View::Front => [-WORKSPACE_X[1], -WORKSPACE_X[0]], // depth = −x
    }
}

/// Fixed orthographic mapping of one view at one image size.
#[derive(Clone, Copy, Debug)]
struct Projector {
    view: View,
    r: Vector3<f32>,
    u: Vector3<f32>,
    d: Vector3<f32>,
    scale: f32,
    uc: f32,
    vc: f32,
    cx: f32,
    cy: f32,
}

impl Projector {
    fn new(view: View, size: (u32, u32)) -> Self {
        let (d, r, u) = basis(view);
        let (hr, vr) = view_ranges(view);
        let w = size.0.max(1) as f32;
        let h = size.1.max(1) as f32;
        let du = hr[1] - hr[0] + 2.0 * MARGIN_M;
        let dv = vr[1] - vr[0] + 2.0 * MARGIN_M;
        let scale = (w / du).min(h / dv);
        Projector { view, r, u, d, scale, uc: 0.5 * (hr[0] + hr[1]), vc: 0.5 * (vr[0] + vr[1]), cx: 0.5 * w, cy: 0.5 * h }
    }

    fn px(&self, p: &Point3<f32>) -> (f32, f32) {
        let pu = p.coords.dot(&self.r);
        let pv = p.coords.dot(&self.u);
        (self.cx + (pu - self.uc) * self.scale, self.cy - (pv - self.vc) * self.scale)
    }

    fn depth(&self, p: &Point3<f32>) -> f32 {
        p.coords.dot(&self.d)
    }

    /// Brightness factor from depth: nearest 1.0, farthest 0.75.
    fn depth_cue(&self, depth: f32) -> f32 {
        let [a, b] = depth_range(self.view);
        let t = ((depth - a) / (b - a)).clamp(0.0, 1.0);
        1.0 - 0.25 * t
    }
}

/// Pixel coordinates (x right, y down, origin at the top-left corner) of the
/// world point `p` in `view` at image `size`; this is the projection used by
/// all rendering functions.
pub fn world_to_pixel(view: View, size: (u32, u32), p: [f32; 3]) -> (f32, f32) {
    Projector::new(view, size).px(&Point3::new(p[0], p[1], p[2]))
}

// ---------------------------------------------------------------------------
// Shading helpers
// ---------------------------------------------------------------------------

/// Direction toward the (fixed) light.
fn light_dir() -> Vector3<f32> {
    Vector3::new(0.4, -0.5, 1.0).normalize()
}

/// Lambert shade in [0.5, 1] for a surface normal.
fn lambert(n: &Vector3<f32>) -> f32 {
    0.5 + 0.5 * n.dot(&light_dir()).max(0.0)
}

fn scale_rgb(rgb: [u8; 3], f: f32) -> [u8; 3] {
    let f = if f.is_finite() { f.max(0.0) } else { 1.0 };
    let c = |v: u8| ((v as f32) * f).round().clamp(0.0, 255.0) as u8;
    [c(rgb[0]), c(rgb[1]), c(rgb[2])]
}

/// Mix `rgb` toward white by `t` ∈ [0, 1].
fn lighten(rgb: [u8; 3], t: f32) -> [u8; 3] {
    let c = |v: u8| ((v as f32) + (255.0 - v as f32) * t).round().clamp(0.0, 255.0) as u8;
    [c(rgb[0]), c(rgb[1]), c(rgb[2])]
}

fn paint_rgba(rgb: [u8; 3], a: u8) -> Paint<'static> {
    let mut p = Paint::default();
    p.set_color_rgba8(rgb[0], rgb[1], rgb[2], a);
    p.anti_alias = true;
    p
}

// ---------------------------------------------------------------------------
// Geometry helpers
// ---------------------------------------------------------------------------

/// 2D convex hull (Andrew's monotone chain), counter-clockwise, no repeats.
fn convex_hull(mut pts: Vec<(f32, f32)>) -> Vec<(f32, f32)> {
    pts.retain(|p| p.0.is_finite() && p.1.is_finite());
    pts.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    pts.dedup_by(|a, b| (a.0 - b.0).abs() < 1e-4 && (a.1 - b.1).abs() < 1e-4);
    if pts.len() < 3 {
        return pts;
    }
    let cross = |o: (f32, f32), a: (f32, f32), b: (f32, f32)| (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0);
    let mut hull: Vec<(f32, f32)> = Vec::with_capacity(pts.len() * 2);
    for &p in pts.iter() {
        while hull.len() >= 2 && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0 {
            hull.pop();
        }
        hull.push(p);
    }
    let lower = hull.len() + 1;
    for &p in pts.iter().rev().skip(1) {
        while hull.len() >= lower && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 0.0 {
            hull.pop();
        }
        hull.push(p);
    }
    hull.pop();
    hull
}

/// `n` points of a circle of `radius` around `c` in the plane spanned by
/// `e1`, `e2`.
fn ring(c: &Point3<f32>, e1: &Vector3<f32>, e2: &Vector3<f32>, radius: f32, n: usize) -> Vec<Point3<f32>> {
    (0..n)
        .map(|i| {
            let t = (i as f32) * std::f32::consts::TAU / (n as f32);
            c + e1 * (radius * t.cos()) + e2 * (radius * t.sin())
        })
        .collect()
}

/// Normal of a round body with axis `axis` that faces the camera best.
fn body_normal(d: &Vector3<f32>, axis: &Vector3<f32>) -> Vector3<f32> {
    let perp = d - axis * d.dot(axis);
    match perp.try_normalize(1e-6) {
        Some(p) => -p,
        None => -d,
    }
}

fn finite3(v: &[f32; 3]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// Whether a drawable has a finite pose and finite, sane shape parameters.
fn is_valid(item: &Drawable) -> bool {
    let t = &item.pose.translation.vector;
    let q = &item.pose.rotation.coords;
    if !t.iter().all(|x| x.is_finite()) || !q.iter().all(|x| x.is_finite()) {
        return false;
    }
    let qn = q.norm();
    if !(qn > 0.5 && qn < 1.5) {
        return false;
    }
    match item.shape {
        Primitive::Cuboid { half } => finite3(&half),
        Primitive::Cylinder { radius, half_height } => radius.is_finite() && half_height.is_finite(),
        Primitive::Ball { radius } => radius.is_finite(),
        Primitive::Capsule { a, b, radius } => finite3(&a) && finite3(&b) && radius.is_finite(),
    }
}

// ---------------------------------------------------------------------------
// Scene -> 2D polygons
// ---------------------------------------------------------------------------

/// One flat 2D polygon to paint, with its depth key.
#[derive(Clone, Debug)]
struct Poly {
    pts: Vec<(f32, f32)>,
    rgb: [u8; 3],
    depth: f32,
    /// Optional highlight polygon drawn on top (balls).
    highlight: Option<Vec<(f32, f32)>>,
}

const RING_N: usize = 24;

/// Turn one valid drawable into polygons (appended to `out`) and its
/// silhouette points in the world (for shadows).
fn item_polys(item: &Drawable, pr: &Projector, out: &mut Vec<Poly>) -> Vec<Point3<f32>> {
    let pose = &item.pose;
    let d = pr.d;
    let push = |pts3: &[Point3<f32>], n: &Vector3<f32>, depth: f32, out: &mut Vec<Poly>| {
        let pts = convex_hull(pts3.iter().map(|p| pr.px(p)).collect());
        if pts.len() >= 3 {
            let f = lambert(n) * pr.depth_cue(depth);
            out.push(Poly { pts, rgb: scale_rgb(item.rgb, f), depth, highlight: None });
        }
    };
    match item.shape {
        Primitive::Cuboid { half } => {
            let h = Vector3::new(half[0].abs(), half[1].abs(), half[2].abs());
            let corner = |sx: f32, sy: f32, sz: f32| pose.transform_point(&Point3::new(sx * h.x, sy * h.y, sz * h.z));
            let mut all = Vec::with_capacity(8);
            for &sx in &[-1.0, 1.0] {
                for &sy in &[-1.0, 1.0] {
                    for &sz in &[-1.0, 1.0] {
                        all.push(corner(sx, sy, sz));
                    }
                }
            }
            // Faces: axis index, sign.
            for axis in 0..3 {
                for &s in &[-1.0f32, 1.0] {
                    let mut nl = Vector3::zeros();
                    nl[axis] = s;
                    let n = pose.rotation * nl;
                    if n.dot(&d) >= -1e-3 {
                        continue; // back-facing or edge-on
                    }
                    let (a1, a2) = ((axis + 1) % 3, (axis + 2) % 3);
                    let mut face = Vec::with_capacity(4);
                    for &(s1, s2) in &[(-1.0f32, -1.0f32), (1.0, -1.0), (1.0, 1.0), (-1.0, 1.0)] {
                        let mut c = [0.0f32; 3];
                        c[axis] = s;
                        c[a1] = s1;
                        c[a2] = s2;
                        face.push(corner(c[0], c[1], c[2]));
                    }
                    let centroid = Point3::from(face.iter().fold(Vector3::zeros(), |acc, p| acc + p.coords) / 4.0);
                    push(&face, &n, pr.depth(&centroid), out);
                }
            }
            // Degenerate (flat) boxes seen edge-on produce no face; that is fine.
            all
        }
        Primitive::Cylinder { radius, half_height } => {
            let r = radius.abs();
            let hh = half_height.abs();
            let axis = pose.rotation * Vector3::z();
            let e1 = pose.rotation * Vector3::x();
            let e2 = pose.rotation * Vector3::y();
            let top_c = pose.transform_point(&Point3::new(0.0, 0.0, hh));
            let bot_c = pose.transform_point(&Point3::new(0.0, 0.0, -hh));
            let top = ring(&top_c, &e1, &e2, r, RING_N);
            let bot = ring(&bot_c, &e1, &e2, r, RING_N);
            let mut all = top.clone();
            all.extend(bot.iter().copied());
            let centre = Point3::from(pose.translation.vector);
            push(&all, &body_normal(&d, &axis), pr.depth(&centre), out);
            // Visible cap (if not edge-on), drawn lighter.
            let (cap, cap_c, n) = if axis.dot(&d) < 0.0 { (&top, top_c, axis) } else { (&bot, bot_c, -axis) };
            if n.dot(&d) < -0.05 {
                let pts = convex_hull(cap.iter().map(|p| pr.px(p)).collect());
                if pts.len() >= 3 {
                    let depth = pr.depth(&cap_c);
                    let f = lambert(&n) * pr.depth_cue(depth);
                    let rgb = lighten(scale_rgb(item.rgb, f), 0.12);
                    out.push(Poly { pts, rgb, depth, highlight: None });
                }
            }
            all
        }
        Primitive::Ball { radius } => {
            let r = radius.abs();
            let c = Point3::from(pose.translation.vector);
            let pts3 = ring(&c, &pr.r, &pr.u, r, RING_N);
            let depth = pr.depth(&c);
            let pts = convex_hull(pts3.iter().map(|p| pr.px(p)).collect());
            if pts.len() >= 3 {
                let f = lambert(&-d) * pr.depth_cue(depth);
                let rgb = scale_rgb(item.rgb, f);
                // Highlight: smaller disc shifted toward the light.
                let l = light_dir();
                let shift = (pr.r * l.dot(&pr.r) + pr.u * l.dot(&pr.u)) * (0.35 * r);
                let hc = c + shift;
                let hl = convex_hull(ring(&hc, &pr.r, &pr.u, 0.45 * r, RING_N).iter().map(|p| pr.px(p)).collect());
                let highlight = if hl.len() >= 3 { Some(hl) } else { None };
                out.push(Poly { pts, rgb, depth, highlight });
            }
            pts3
        }
        Primitive::Capsule { a, b, radius } => {
            let r = radius.abs();
            let pa = pose.transform_point(&Point3::new(a[0], a[1], a[2]));
            let pb = pose.transform_point(&Point3::new(b[0], b[1], b[2]));
            let mut all = ring(&pa, &pr.r, &pr.u, r, RING_N);
            all.extend(ring(&pb, &pr.r, &pr.u, r, RING_N));
            let axis = (pb - pa).try_normalize(1e-6).unwrap_or_else(|| -d);
            let mid = Point3::from((pa.coords + pb.coords) * 0.5);
            push(&all, &body_normal(&d, &axis), pr.depth(&mid), out);
            // Shadow silhouette: rings in the horizontal plane.
            let mut sil = ring(&pa, &Vector3::x(), &Vector3::y(), r, 12);
            sil.extend(ring(&pb, &Vector3::x(), &Vector3::y(), r, 12));
            sil
        }
    }
}

// ---------------------------------------------------------------------------
// Painting
// ---------------------------------------------------------------------------

fn new_pixmap(w: u32, h: u32) -> Pixmap {
    let w = w.clamp(1, MAX_SIDE);
    let h = h.clamp(1, MAX_SIDE);
    match Pixmap::new(w, h) {
        Some(p) => p,
        None => one_by_one(),
    }
}

fn one_by_one() -> Pixmap {
    // A 1×1 RGBA pixmap is always a valid size; this cannot fail.
    #[allow(clippy::expect_used)]
    Pixmap::new(1, 1).expect("1x1 pixmap is always valid")
}

fn fill_poly(pm: &mut Pixmap, pts: &[(f32, f32)], paint: &Paint) -> Option<tiny_skia::Path> {
    let mut pb = PathBuilder::new();
    let (x0, y0) = *pts.first()?;
    pb.move_to(x0, y0);
    for &(x, y) in &pts[1..] {
        pb.line_to(x, y);
    }
    pb.close();
    let path = pb.finish()?;
    pm.fill_path(&path, paint, FillRule::Winding, Transform::identity(), None);
    Some(path)
}

fn line(pm: &mut Pixmap, a: (f32, f32), b: (f32, f32), rgb: [u8; 3], alpha: u8, width: f32) {
    let mut pb = PathBuilder::new();
    pb.move_to(a.0, a.1);
    pb.line_to(b.0, b.1);
    if let Some(path) = pb.finish() {
        let stroke = Stroke { width, ..Stroke::default() };
        pm.stroke_path(&path, &paint_rgba(rgb, alpha), &stroke, Transform::identity(), None);
    }
}

fn fill_rect_px(pm: &mut Pixmap, x: f32, y: f32, w: f32, h: f32, rgb: [u8; 3]) {
    if let Some(rect) = Rect::from_xywh(x, y, w, h) {
        let mut p = paint_rgba(rgb, 255);
        p.anti_alias = false;
        pm.fill_rect(rect, &p, Transform::identity(), None);
    }
}

fn draw_background(pm: &mut Pixmap, pr: &Projector, table_rgb: [u8; 3]) {
    let (w, h) = (pm.width() as f32, pm.height() as f32);
    let grid = scale_rgb(table_rgb, 0.82);
    let lw = (pr.scale * 0.0015).clamp(0.5, 2.0);
    let steps = |r: [f32; 2]| -> Vec<f32> {
        let lo = (r[0] * 10.0).ceil() as i32;
        let hi = (r[1] * 10.0).floor() as i32;
        (lo..=hi).map(|i| i as f32 * 0.1).collect()
    };
    match pr.view {
        View::Top => {
            pm.fill(Color::from_rgba8(table_rgb[0], table_rgb[1], table_rgb[2], 255));
            let (xr, yr) = (WORKSPACE_X, WORKSPACE_Y);
            let p = |x: f32, y: f32| pr.px(&Point3::new(x, y, 0.0));
            for x in steps(xr) {
                let a = if x.abs() < 1e-4 { 200 } else { 120 };
                line(pm, p(x, yr[0]), p(x, yr[1]), grid, a, lw);
            }
            for y in steps(yr) {
                let a = if y.abs() < 1e-4 { 200 } else { 120 };
                line(pm, p(xr[0], y), p(xr[1], y), grid, a, lw);
            }
        }
        View::Side | View::Front => {
            pm.fill(Color::from_rgba8(SKY_RGB[0], SKY_RGB[1], SKY_RGB[2], 255));
            let (hr, vr) = view_ranges(pr.view);
            let p = |u: f32, v: f32| {
                let q = pr.r * u + pr.u * v;
                pr.px(&Point3::from(q))
            };
            // Faint height grid above the table.
            let sky_grid = scale_rgb(SKY_RGB, 0.88);
            for u in steps(hr) {
                line(pm, p(u, 0.0), p(u, vr[1]), sky_grid, 160, lw);
            }
            for v in steps([0.1, vr[1]]) {
                line(pm, p(hr[0], v), p(hr[1], v), sky_grid, 160, lw);
            }
            // Table: everything below z = 0.
            let (_, ty) = p(0.0, 0.0);
            fill_rect_px(pm, 0.0, ty, w, (h - ty).max(0.0), table_rgb);
            line(pm, (0.0, ty), (w, ty), scale_rgb(table_rgb, 0.55), 255, (lw * 1.5).max(1.0));
        }
    }
}

/// Paint the items onto `pm` (which already has its background).
fn draw_items(pm: &mut Pixmap, items: &[Drawable], pr: &Projector) {
    let mut polys: Vec<Poly> = Vec::new();
    let mut shadows: Vec<Vec<(f32, f32)>> = Vec::new();
    let l = light_dir();
    for item in items.iter().filter(|it| is_valid(it)) {
        let sil = item_polys(item, pr, &mut polys);
        if pr.view == View::Top {
            // Project the silhouette onto the table along the light.
            let pts: Vec<(f32, f32)> = sil
                .iter()
                .map(|p| {
                    let z = p.z.max(0.0);
                    let q = p - l * (z / l.z);
                    pr.px(&Point3::new(q.x, q.y, 0.0))
                })
                .collect();
            let hull = convex_hull(pts);
            if hull.len() >= 3 {
                shadows.push(hull);
            }
        }
    }
    // Shadows go to their own layer first so overlapping shadows do not
    // darken each other, then the layer is blended onto the table.
    if !shadows.is_empty() {
        if let Some(mut layer) = Pixmap::new(pm.width(), pm.height()) {
            let shadow_paint = paint_rgba([0, 0, 0], 255);
            for s in &shadows {
                let _ = fill_poly(&mut layer, s, &shadow_paint);
            }
            let pp = PixmapPaint { opacity: 0.16, ..PixmapPaint::default() };
            pm.draw_pixmap(0, 0, layer.as_ref(), &pp, Transform::identity(), None);
        }
    }
    // Far first; stable sort keeps input order for ties.
    polys.sort_by(|a, b| b.depth.total_cmp(&a.depth));
    let stroke = Stroke { width: (pr.scale * 0.0022).clamp(0.6, 2.5), ..Stroke::default() };
    for p in &polys {
        if let Some(path) = fill_poly(pm, &p.pts, &paint_rgba(p.rgb, 255)) {
            if let Some(hl) = &p.highlight {
                let _ = fill_poly(pm, hl, &paint_rgba(lighten(p.rgb, 0.35), 140));
            }
            let outline = paint_rgba(scale_rgb(p.rgb, 0.45), 230);
            pm.stroke_path(&path, &outline, &stroke, Transform::identity(), None);
        }
    }
}

/// Render one orthographic view of a scene at `size` (width, height) pixels.
/// `table_rgb` is the table colour. Items with non-finite poses or shapes are
/// skipped; a zero-size request gives a 1×1 pixmap.
pub fn render_view(items: &[Drawable], view: View, size: (u32, u32), table_rgb: [u8; 3]) -> Pixmap {
    let mut pm = new_pixmap(size.0, size.1);
    let pr = Projector::new(view, (pm.width(), pm.height()));
    draw_background(&mut pm, &pr, table_rgb);
    draw_items(&mut pm, items, &pr);
    pm
}

/// Top view (left half) and side view (right half) side by side in one image
/// of `size` (width, height) pixels.
pub fn render_scene(items: &[Drawable], table_rgb: [u8; 3], size: (u32, u32)) -> Pixmap {
    let mut pm = new_pixmap(size.0, size.1);
    let (w, h) = (pm.width(), pm.height());
    let wl = w / 2;
    let wr = w - wl;
    if wl == 0 || wr == 0 {
        return render_view(items, View::Top, (w, h), table_rgb);
    }
    let top = render_view(items, View::Top, (wl, h), table_rgb);
    let side = render_view(items, View::Side, (wr, h), table_rgb);
    let pp = PixmapPaint::default();
    pm.draw_pixmap(0, 0, top.as_ref(), &pp, Transform::identity(), None);
    pm.draw_pixmap(wl as i32, 0, side.as_ref(), &pp, Transform::identity(), None);
    fill_rect_px(&mut pm, wl as f32 - 1.0, 0.0, 2.0, h as f32, [60, 60, 60]);
    pm
}

/// Height (pixels) of the coloured band drawn under each strip cell of
/// height `cell_h`.
pub fn strip_band_height(cell_h: u32) -> u32 {
    (cell_h / 16).clamp(3, 24)
}

/// Size (width, height) of the image [`render_strip`] produces for `n`
/// frames: `min(cols, n)` cells per row, `ceil(n / cols)` rows, each row
/// `cell.1 + strip_band_height(cell.1)` pixels tall. `cols == 0` is taken as 1.
/// Returns (1, 1) for no frames or a zero-size cell.
pub fn strip_size(n: usize, cell: (u32, u32), cols: usize) -> (u32, u32) {
    if n == 0 || cell.0 == 0 || cell.1 == 0 {
        return (1, 1);
    }
    let cols = cols.max(1).min(n);
    let rows = n.div_ceil(cols);
    let w = (cols as u64).saturating_mul(cell.0 as u64);
    let h = (rows as u64).saturating_mul(cell.1 as u64 + strip_band_height(cell.1) as u64);
    (w.min(u32::MAX as u64) as u32, h.min(u32::MAX as u64) as u32)
}

/// A grid of frames (each frame is one scene's drawables), `cols` per row,
/// each cell `cell` (width, height) pixels showing `view`, with a thin band
/// under each cell coloured `bands[i]` (grey where `bands` is short), e.g. to
/// show which subtask was active. See [`strip_size`] for the image size;
/// an image too large to allocate, no frames or a zero-size cell give 1×1.
pub fn render_strip(frames: &[Vec<Drawable>], bands: &[[u8; 3]], view: View, cell: (u32, u32), cols: usize, table_rgb: [u8; 3]) -> Pixmap {
    let (w, h) = strip_size(frames.len(), cell, cols);
    if (w, h) == (1, 1) || w > MAX_SIDE || h > MAX_SIDE {
        return one_by_one();
    }
    let mut pm = new_pixmap(w, h);
    if (pm.width(), pm.height()) != (w, h) {
        return one_by_one();
    }
    let cols = cols.max(1).min(frames.len());
    let band_h = strip_band_height(cell.1);
    let row_h = cell.1 + band_h;
    let pp = PixmapPaint::default();
    for (i, frame) in frames.iter().enumerate() {
        let (cx, cy) = ((i % cols) as u32 * cell.0, (i / cols) as u32 * row_h);
        let img = render_view(frame, view, cell, table_rgb);
        pm.draw_pixmap(cx as i32, cy as i32, img.as_ref(), &pp, Transform::identity(), None);
        let band = bands.get(i).copied().unwrap_or(DEFAULT_BAND_RGB);
        fill_rect_px(&mut pm, cx as f32, (cy + cell.1) as f32, cell.0 as f32, band_h as f32, band);
        if i % cols != 0 {
            fill_rect_px(&mut pm, cx as f32, cy as f32, 1.0, row_h as f32, [40, 40, 40]);
        }
    }
    pm
}

/// Encode a pixmap as PNG bytes.
pub fn encode_png(p: &Pixmap) -> std::io::Result<Vec<u8>> {
    p.encode_png().map_err(|e| std::io::Error::other(format!("PNG encoding failed: {e}")))
}

/// Encode a pixmap as PNG and write it to `path`.
pub fn save_png(p: &Pixmap, path: &std::path::Path) -> std::io::Result<()> {
    let bytes = encode_png(p)?;
    std::fs::write(path, bytes).map_err(|e| std::io::Error::new(e.kind(), format!("writing PNG to {}: {e}", path.display())))
}

/// Straight (non-premultiplied) RGBA of pixel (x, y); `[0, 0, 0, 0]` when
/// out of bounds.
pub fn rgba_of(p: &Pixmap, x: u32, y: u32) -> [u8; 4] {
    match p.pixel(x, y) {
        Some(c) => {
            let c = c.demultiply();
            [c.red(), c.green(), c.blue(), c.alpha()]
        }
        None => [0, 0, 0, 0],
    }
}

#[cfg(test)]
mod tests;
