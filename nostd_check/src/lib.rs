//! A `#![no_std]` artifact with no global allocator that links the core. See Cargo.toml.
//! Each module of the core is referenced here so its code is really linked.
#![no_std]

use trackletmapper_core::classes::SurfaceClass;

#[panic_handler]
fn panic(_info: &core::panic::PanicInfo) -> ! {
    loop {}
}

/// Keeps a use of every core module alive in the link.
#[no_mangle]
pub extern "C" fn trackletmapper_nostd_check(train_id: u8) -> u32 {
    let mut acc = 0u32;
    if let Some(class) = SurfaceClass::from_train_id(train_id) {
        acc = acc.wrapping_add(u32::from(class.colour()[0]));
    }
    acc
}

/// Links the map path of the core: quantise, fuse, roll, costmap + smoothing, A*.
#[no_mangle]
pub extern "C" fn nostd_check_map(x: i32, y: i32, code: u8) -> u32 {
    use trackletmapper_core::costmap::{CostTable, Costmap, GaussianKernel, SmoothScratch};
    use trackletmapper_core::grid::{CellCoord, GridConfig, LogOddsGrid};
    use trackletmapper_core::plan::{PlanConfig, PlanScratch};
    use trackletmapper_core::quant;

    let mut grid: LogOddsGrid<16, 16, 4> =
        LogOddsGrid::new(CellCoord::new(0, 0), GridConfig::DEFAULT);
    let cell = CellCoord::new(x, y);
    let codes = [code, quant::quantize::<4>(0.5), quant::CODE_NEUTRAL, 7];
    let _ = grid.fuse(cell, &codes);
    let mut acc = grid.entropy(cell).ok().flatten().map_or(0, |e| e.to_bits());
    grid.recenter(CellCoord::new(x / 2, y / 2));
    let mut costs: Costmap<16, 16> = Costmap::new(grid.origin());
    costs.fill_from_grid(&grid, &CostTable::SURFACE_DEFAULT);
    let mut smooth = SmoothScratch::<16>::new();
    let kernel = GaussianKernel::new(2.0, 4.0).unwrap_or(GaussianKernel::IDENTITY);
    let _ = costs.smooth(&kernel, &mut smooth);
    let mut scratch: PlanScratch<256, 256> = PlanScratch::new();
    let mut path = [CellCoord::default(); 64];
    match costs.plan(
        grid.origin(),
        cell,
        &PlanConfig::DEFAULT,
        &mut scratch,
        &mut path,
    ) {
        Ok(out) => acc = acc.wrapping_add(out.cost),
        Err(_) => acc = acc.wrapping_add(1),
    }
    acc
}

/// Links the geometry / annotation path of the core: camera projection and unprojection,
/// ray–ground intersection, footprint clipping + rasterization with the occlusion test,
/// LiDAR splat + densification + obstacle marking, boxes, train-id resolution.
#[no_mangle]
pub extern "C" fn nostd_check_geometry(x: f32, y: f32, yaw: f32, k1: f32) -> u32 {
    use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion};
    use trackletmapper_core::camera::{Distortion, PinholeCamera, Plane};
    use trackletmapper_core::footprint::{
        resolve_in_place, Annotator, DepthImage, FlagImage, GroundPose, Occlusion, SourceFlags,
    };
    use trackletmapper_core::obstacle::{
        fill_boxes, obstacles_from_points, DensifyParams, PixelBox, PlaneGround,
        DEFAULT_OBSTACLE_HEIGHT_M,
    };
    const W: usize = 32;
    const H: usize = 24;
    let Ok(cam) = PinholeCamera::new(20.0, 20.0, 15.5, 11.5, W as u32, H as u32)
        .and_then(|c| c.with_distortion(Distortion::from_opencv([k1, 0.0, 0.0, 0.0, 0.0])))
    else {
        return 0;
    };
    let world_from_camera = Isometry3::from_parts(
        Translation3::new(x, y, 1.5),
        UnitQuaternion::from_euler_angles(
            -core::f32::consts::FRAC_PI_2,
            0.0,
            yaw - core::f32::consts::FRAC_PI_2,
        ),
    );
    let camera_from_world = world_from_camera.inverse();
    let mut acc = 0u32;
    if let Ok((p, _)) = cam.pixel_to_plane(&world_from_camera, 16.0, 20.0, &Plane::ground(0.0)) {
        acc = acc.wrapping_add(p.x.to_bits());
    }
    let mut flags = [0u8; W * H];
    let mut depth = [0.0f32; W * H];
    let mut height = [0.0f32; W * H];
    let Ok(mut img) = FlagImage::new(W, H, &mut flags) else {
        return acc;
    };
    let pts = (0..64).map(|i| Point3::new(x + 3.0 + i as f32 * 0.1, y, (i % 8) as f32 * 0.1));
    if let Ok(n) = obstacles_from_points(
        &cam,
        &camera_from_world,
        pts,
        &PlaneGround(Plane::ground(0.0)),
        DEFAULT_OBSTACLE_HEIGHT_M,
        &DensifyParams::default(),
        &mut depth,
        &mut height,
        &mut img,
    ) {
        acc = acc.wrapping_add(n as u32);
    }
    acc = acc.wrapping_add(fill_boxes(
        &[PixelBox {
            x0: 1.0,
            y0: 1.0,
            x1: 4.0,
            y1: 3.0,
        }],
        &mut img,
    ) as u32);
    let poses = [
        GroundPose::new(x, y, 0.0, yaw),
        GroundPose::new(x + 5.0, y, 0.0, yaw),
        GroundPose::new(x + 9.0, y + 1.0, 0.0, yaw),
    ];
    if let (Ok(ann), Ok(d)) = (
        Annotator::new(&cam, &camera_from_world),
        DepthImage::new(W, H, &depth),
    ) {
        if let Ok(s) = ann.paint_track(
            &poses,
            0.5,
            SourceFlags::EGO,
            &mut img,
            Some((&d, &Occlusion::default())),
        ) {
            acc = acc.wrapping_add(s.pixels as u32);
        }
    }
    resolve_in_place(img.data_mut());
    if let Ok(q) = cam.unproject(3.0, 4.0, 2.0) {
        acc = acc.wrapping_add(q.x.to_bits());
    }
    acc.wrapping_add(u32::from(img.data().iter().fold(0u8, |a, b| a ^ b)))
}

/// Links the wire protocol: encodes a request frame, streams it through the incremental
/// decoder (after a garbage prefix) and returns a checksum of what came out.
#[no_mangle]
pub extern "C" fn nostd_check_wire(seq: u16, x: i32, y: i32) -> u32 {
    use trackletmapper_core::grid::CellCoord;
    use trackletmapper_core::wire::{
        encode_frame, FrameDecoder, Request, RequestFrame, MAX_ENCODED, MAX_FRAME,
    };
    let frame = RequestFrame {
        seq,
        request: Request::Plan {
            start: None,
            goal: CellCoord::new(x, y),
        },
    };
    let mut buf = [0u8; MAX_FRAME];
    let Ok(n) = encode_frame(&frame, &mut buf) else {
        return 0;
    };
    let mut dec = FrameDecoder::<MAX_ENCODED>::new();
    let mut acc = 0u32;
    for &b in [0x55u8, 0x00].iter().chain(buf.get(..n).unwrap_or(&[])) {
        if let Ok(Some(RequestFrame { seq, .. })) = dec.feed_message::<RequestFrame>(b) {
            acc = acc.wrapping_add(u32::from(seq)).wrapping_add(n as u32);
        }
    }
    acc
}
