//! Tests for the software renderer.

use super::*;
use nalgebra::{Isometry3, Translation3, UnitQuaternion};

const TABLE: [u8; 3] = [200, 180, 150];

fn cube(at: [f32; 3], half: f32, rgb: [u8; 3]) -> Drawable {
    Drawable {
        shape: Primitive::Cuboid { half: [half; 3] },
        pose: Isometry3::from_parts(Translation3::new(at[0], at[1], at[2]), UnitQuaternion::identity()),
        rgb,
    }
}

fn px_at(view: View, size: (u32, u32), p: [f32; 3]) -> (u32, u32) {
    let (x, y) = world_to_pixel(view, size, p);
    (x.round() as u32, y.round() as u32)
}

fn is_reddish(c: [u8; 4]) -> bool {
    c[0] > 120 && c[1] < 60 && c[2] < 60 && c[3] == 255
}

fn is_bluish(c: [u8; 4]) -> bool {
    c[2] > 120 && c[0] < 60 && c[1] < 60 && c[3] == 255
}

#[test]
fn red_cube_top_view_is_red_at_its_pixel() {
    let size = (400, 400);
    let items = vec![cube([0.3, 0.0, 0.02], 0.02, [255, 0, 0])];
    let img = render_view(&items, View::Top, size, TABLE);
    assert_eq!((img.width(), img.height()), size);
    let (x, y) = px_at(View::Top, size, [0.3, 0.0, 0.04]);
    assert!(is_reddish(rgba_of(&img, x, y)), "{:?}", rgba_of(&img, x, y));
    // Off the grid lines, the empty table is exactly the table colour.
    let (x2, y2) = px_at(View::Top, size, [0.31, 0.012, 0.04]);
    assert!(is_reddish(rgba_of(&img, x2, y2)));
    let empty = render_view(&[], View::Top, size, TABLE);
    assert_eq!(rgba_of(&empty, x2, y2), [TABLE[0], TABLE[1], TABLE[2], 255]);
    // On a grid line it stays close to the table colour.
    let c = rgba_of(&empty, x, y);
    for k in 0..3 {
        assert!((c[k] as i32 - TABLE[k] as i32).abs() < 40, "{c:?}");
    }
}

#[test]
fn red_cube_side_and_front_views() {
    let size = (300, 240);
    let items = vec![cube([0.3, 0.0, 0.02], 0.02, [255, 0, 0])];
    for view in [View::Side, View::Front] {
        let img = render_view(&items, view, size, TABLE);
        let (x, y) = px_at(view, size, [0.3, 0.0, 0.02]);
        assert!(is_reddish(rgba_of(&img, x, y)), "{view:?}: {:?}", rgba_of(&img, x, y));
        // Well above the cube is sky, not red.
        let (x, y) = px_at(view, size, [0.3, 0.0, 0.2]);
        assert!(!is_reddish(rgba_of(&img, x, y)));
    }
}

#[test]
fn projection_axes() {
    let s = (400, 300);
    let (x0, y0) = world_to_pixel(View::Top, s, [0.0, 0.0, 0.0]);
    let (x1, y1) = world_to_pixel(View::Top, s, [0.1, 0.1, 0.0]);
    assert!(x1 > x0 && y1 < y0, "top: +x right, +y up");
    let (x0, y0) = world_to_pixel(View::Side, s, [0.0, 0.0, 0.0]);
    let (x1, y1) = world_to_pixel(View::Side, s, [0.1, 0.3, 0.1]);
    assert!(x1 > x0 && y1 < y0);
    let (x0, _) = world_to_pixel(View::Front, s, [0.0, 0.0, 0.0]);
    let (x1, _) = world_to_pixel(View::Front, s, [0.0, 0.1, 0.0]);
    assert!(x1 > x0, "front: +y right");
    // The workspace fits inside the image.
    for v in [View::Top, View::Side, View::Front] {
        for p in [[-0.1, -0.4, 0.0], [0.6, 0.4, 0.5]] {
            let (x, y) = world_to_pixel(v, s, p);
            assert!(x >= 0.0 && x <= s.0 as f32 && y >= 0.0 && y <= s.1 as f32, "{v:?} {p:?}");
        }
    }
}

#[test]
fn blue_on_red_shows_blue_from_above() {
    let size = (400, 400);
    // Given in both orders: depth sorting must not depend on input order.
    let red = cube([0.3, 0.1, 0.02], 0.02, [255, 0, 0]);
    let blue = cube([0.3, 0.1, 0.06], 0.02, [0, 0, 255]);
    for items in [vec![red.clone(), blue.clone()], vec![blue.clone(), red.clone()]] {
        let img = render_view(&items, View::Top, size, TABLE);
        let (x, y) = px_at(View::Top, size, [0.305, 0.105, 0.08]);
        assert!(is_bluish(rgba_of(&img, x, y)), "{:?}", rgba_of(&img, x, y));
        // From the side both are visible, stacked.
        let img = render_view(&items, View::Side, size, TABLE);
        let (x, y) = px_at(View::Side, size, [0.3, 0.0, 0.02]);
        assert!(is_reddish(rgba_of(&img, x, y)));
        let (x, y) = px_at(View::Side, size, [0.3, 0.0, 0.06]);
        assert!(is_bluish(rgba_of(&img, x, y)));
    }
}

#[test]
fn near_item_hides_far_item_in_side_view() {
    let size = (400, 300);
    let far = cube([0.3, 0.1, 0.03], 0.03, [255, 0, 0]);
    let near = cube([0.3, -0.1, 0.03], 0.03, [0, 0, 255]);
    for items in [vec![far.clone(), near.clone()], vec![near.clone(), far.clone()]] {
        let img = render_view(&items, View::Side, size, TABLE);
        let (x, y) = px_at(View::Side, size, [0.3, 0.0, 0.03]);
        assert!(is_bluish(rgba_of(&img, x, y)));
    }
}

#[test]
fn other_primitives_draw_their_colour() {
    let size = (400, 400);
    let id = UnitQuaternion::identity();
    let at = |x: f32, y: f32, z: f32| Isometry3::from_parts(Translation3::new(x, y, z), id);
    let items = vec![
        Drawable { shape: Primitive::Ball { radius: 0.03 }, pose: at(0.1, 0.2, 0.03), rgb: [255, 0, 0] },
        Drawable { shape: Primitive::Cylinder { radius: 0.03, half_height: 0.04 }, pose: at(0.3, 0.2, 0.04), rgb: [255, 0, 0] },
        Drawable {
            shape: Primitive::Capsule { a: [-0.05, 0.0, 0.0], b: [0.05, 0.0, 0.0], radius: 0.02 },
            pose: at(0.4, -0.2, 0.1),
            rgb: [255, 0, 0],
        },
    ];
    for view in [View::Top, View::Side] {
        let img = render_view(&items, view, size, TABLE);
        for p in [[0.1, 0.2, 0.03], [0.3, 0.2, 0.04], [0.4, -0.2, 0.1]] {
            let (x, y) = px_at(view, size, p);
            assert!(is_reddish(rgba_of(&img, x, y)), "{view:?} {p:?} {:?}", rgba_of(&img, x, y));
        }
    }
}

#[test]
fn strip_size_matches_frames_and_cols() {
    let cell = (120, 100);
    let band = strip_band_height(cell.1);
    let frames: Vec<Vec<Drawable>> = (0..7).map(|i| vec![cube([0.1 + 0.05 * i as f32, 0.0, 0.02], 0.02, [255, 0, 0])]).collect();
    let bands = vec![[0, 200, 0]; 7];
    let img = render_strip(&frames, &bands, View::Top, cell, 3, TABLE);
    assert_eq!((img.width(), img.height()), (3 * 120, 3 * (100 + band)));
    assert_eq!((img.width(), img.height()), strip_size(7, cell, 3));
    // Band colour under the first cell.
    assert_eq!(rgba_of(&img, 60, 100 + band / 2), [0, 200, 0, 255]);
    // More cols than frames: one row of exactly N cells.
    let img = render_strip(&frames[..2], &bands, View::Side, cell, 10, TABLE);
    assert_eq!((img.width(), img.height()), (240, 100 + band));
    // Missing bands fall back to grey, cols = 0 is one column.
    let img = render_strip(&frames[..2], &[], View::Top, cell, 0, TABLE);
    assert_eq!((img.width(), img.height()), (120, 2 * (100 + band)));
    assert_eq!(rgba_of(&img, 60, 100 + band / 2), [128, 128, 128, 255]);
}

#[test]
fn scene_is_requested_size() {
    let items = vec![cube([0.3, 0.0, 0.02], 0.02, [255, 0, 0])];
    let img = render_scene(&items, TABLE, (640, 300));
    assert_eq!((img.width(), img.height()), (640, 300));
    let (x, y) = px_at(View::Top, (320, 300), [0.3, 0.0, 0.04]);
    assert!(is_reddish(rgba_of(&img, x, y)));
    let (x, y) = px_at(View::Side, (320, 300), [0.3, 0.0, 0.02]);
    assert!(is_reddish(rgba_of(&img, x + 320, y)));
}

#[test]
fn degenerate_inputs_do_not_panic() {
    let nan_pose = Drawable {
        shape: Primitive::Cuboid { half: [0.02; 3] },
        pose: Isometry3::from_parts(Translation3::new(f32::NAN, 0.0, 0.0), UnitQuaternion::identity()),
        rgb: [255, 0, 0],
    };
    let nan_shape = Drawable { shape: Primitive::Ball { radius: f32::NAN }, ..cube([0.3, 0.0, 0.0], 0.0, [0, 0, 0]) };
    let inf_capsule = Drawable {
        shape: Primitive::Capsule { a: [0.0; 3], b: [f32::INFINITY, 0.0, 0.0], radius: 0.01 },
        ..cube([0.3, 0.0, 0.0], 0.0, [0, 0, 0])
    };
    let zero = cube([0.3, 0.0, 0.0], 0.0, [0, 255, 0]);
    let negative = cube([0.3, 0.0, 0.0], -0.02, [0, 255, 0]);
    let coincident =
        Drawable { shape: Primitive::Capsule { a: [0.0; 3], b: [0.0; 3], radius: 0.02 }, ..cube([0.2, 0.0, 0.1], 0.0, [0, 0, 0]) };
    let items = vec![nan_pose, nan_shape, inf_capsule, zero, negative, coincident];
    for view in [View::Top, View::Side, View::Front] {
        for size in [(0, 0), (0, 50), (50, 0), (1, 1), (3, 2), (64, 64)] {
            let img = render_view(&items, view, size, TABLE);
            assert!(img.width() >= 1 && img.height() >= 1);
            let _ = render_view(&[], view, size, TABLE);
        }
    }
    // The NaN cube left no red anywhere.
    let img = render_view(&items[..1], View::Top, (64, 64), TABLE);
    for y in 0..img.height() {
        for x in 0..img.width() {
            assert!(!is_reddish(rgba_of(&img, x, y)));
        }
    }
    for size in [(0, 0), (1, 0), (1, 1)] {
        let img = render_scene(&items, TABLE, size);
        assert!(img.width() >= 1 && img.height() >= 1);
    }
    assert_eq!(render_strip(&[], &[], View::Top, (10, 10), 3, TABLE).width(), 1);
    let one = vec![items.clone()];
    assert_eq!(render_strip(&one, &[], View::Top, (0, 10), 3, TABLE).width(), 1);
    // Absurd strip sizes fall back to 1×1 instead of allocating.
    let img = render_strip(&one, &[], View::Top, (u32::MAX, u32::MAX), 3, TABLE);
    assert_eq!((img.width(), img.height()), (1, 1));
    assert_eq!(rgba_of(&img, 5, 5), [0, 0, 0, 0]);
}

#[test]
fn png_roundtrip_and_error() {
    let img = render_view(&[cube([0.3, 0.0, 0.02], 0.02, [255, 0, 0])], View::Top, (32, 32), TABLE);
    let bytes = encode_png(&img).expect("encode");
    assert_eq!(&bytes[1..4], b"PNG");
    let dir = std::env::temp_dir().join(format!("istar_render_test_{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("mkdir");
    let path = dir.join("t.png");
    save_png(&img, &path).expect("save");
    assert!(std::fs::metadata(&path).map(|m| m.len() > 8).unwrap_or(false));
    let _ = std::fs::remove_dir_all(&dir);
    // Writing into a missing directory is an error, not a panic.
    let bad = std::env::temp_dir().join("istar_render_no_such_dir_x9").join("a").join("b.png");
    assert!(save_png(&img, &bad).is_err());
}
