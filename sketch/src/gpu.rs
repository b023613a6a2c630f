//! The wgpu renderer: the same buffers as [`crate::CpuRenderer`], rasterised on a GPU.
//!
//! The vertex work is done on the CPU (a few thousand corners: projecting them costs less
//! than a uniform upload), so the shader is a pass-through and the pipeline needs no bind
//! group. The GPU rasterises with the standard rules (pixel-centre sampling, top-left fill,
//! 1/depth interpolation), writing the face id (+1, 0 = background) to an `R32Uint` target
//! and the view depth to an `R32Float` target, with a `Depth32Float` test. Normals are then
//! looked up per face on the CPU exactly as the CPU renderer does, so the two paths differ
//! only in rasterisation details, which the agreement test bounds.
//!
//! The adapter is found at run time (`WGPU_BACKEND`, `WGPU_ADAPTER_NAME` and the other wgpu
//! environment variables apply); [`WgpuRenderer::new`] fails with [`SketchError::NoGpu`]
//! when there is none, and [`AutoRenderer`] then falls back to the CPU.

use std::sync::{mpsc, Arc};

use glam::{Mat4, Vec3};
use wgpu::util::DeviceExt;

use crate::buffers::{check_mesh, check_size, view_face_normals};
use crate::camera::{FOV_Y_DEG, NEAR};
use crate::{Camera, CpuRenderer, RenderBuffers, Renderer, SketchError};

/// Far clipping plane for the GPU depth test; all of a normalised mesh is much nearer.
const FAR: f32 = 100.0;

const SHADER: &str = r#"
struct VertexOut {
    @builtin(position) position: vec4<f32>,
    @location(0) depth: f32,
    @location(1) @interpolate(flat) face: u32,
};

@vertex
fn vs_main(@location(0) clip: vec4<f32>, @location(1) depth: f32, @location(2) face: u32) -> VertexOut {
    var out: VertexOut;
    out.position = clip;
    out.depth = depth;
    out.face = face;
    return out;
}

struct FragmentOut {
    @location(0) face: u32,
    @location(1) depth: f32,
};

@fragment
fn fs_main(v: VertexOut) -> FragmentOut {
    var out: FragmentOut;
    out.face = v.face;
    out.depth = v.depth;
    return out;
}
"#;

/// One triangle corner as uploaded: clip position, view depth, face id + 1.
#[repr(C)]
#[derive(Debug, Clone, Copy, bytemuck::Pod, bytemuck::Zeroable)]
struct Corner {
    clip: [f32; 4],
    depth: f32,
    face: u32,
}

/// A renderer on a wgpu device (see the module docs).
#[derive(Debug)]
pub struct WgpuRenderer {
    device: wgpu::Device,
    queue: wgpu::Queue,
    pipeline: wgpu::RenderPipeline,
    adapter: String,
}

impl WgpuRenderer {
    /// Finds an adapter and builds the pipeline; [`SketchError::NoGpu`] when none is usable.
    pub fn new() -> Result<WgpuRenderer, SketchError> {
        let instance =
            wgpu::Instance::new(wgpu::InstanceDescriptor::new_without_display_handle().with_env());
        let adapter =
            pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions::default()))
                .map_err(|e| SketchError::NoGpu(e.to_string()))?;
        let info = adapter.get_info();
        let adapter_name = format!("{} ({:?}, {:?})", info.name, info.backend, info.device_type);
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("meshpad-sketch"),
            required_limits: wgpu::Limits::downlevel_defaults().using_resolution(adapter.limits()),
            ..Default::default()
        }))
        .map_err(|e| SketchError::NoGpu(format!("{adapter_name}: {e}")))?;
        // wgpu's default reaction to an uncaptured error is a panic; every call below runs in
        // an error scope instead, so anything reaching this handler is already reported.
        device.on_uncaptured_error(Arc::new(|_| {}));
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let pipeline = build_pipeline(&device);
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(SketchError::NoGpu(format!("{adapter_name}: pipeline: {e}")));
        }
        Ok(WgpuRenderer {
            device,
            queue,
            pipeline,
            adapter: adapter_name,
        })
    }

    /// The adapter in use, for logs: name, backend and device type.
    pub fn adapter(&self) -> &str {
        &self.adapter
    }

    fn draw(&self, corners: &[Corner], size: u32) -> Result<(Vec<u32>, Vec<f32>), SketchError> {
        let device = &self.device;
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let oom = device.push_error_scope(wgpu::ErrorFilter::OutOfMemory);
        let extent = wgpu::Extent3d {
            width: size,
            height: size,
            depth_or_array_layers: 1,
        };
        let target = |format, usage| {
            device.create_texture(&wgpu::TextureDescriptor {
                label: None,
                size: extent,
                mip_level_count: 1,
                sample_count: 1,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats: &[],
            })
        };
        let copy = wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC;
        let face_tex = target(wgpu::TextureFormat::R32Uint, copy);
        let depth_tex = target(wgpu::TextureFormat::R32Float, copy);
        let zbuf = target(
            wgpu::TextureFormat::Depth32Float,
            wgpu::TextureUsages::RENDER_ATTACHMENT,
        );
        let face_view = face_tex.create_view(&Default::default());
        let depth_view = depth_tex.create_view(&Default::default());
        let zbuf_view = zbuf.create_view(&Default::default());
        // Rows padded to the copy alignment; 4 bytes per texel in both targets.
        let row = (size * 4).div_ceil(wgpu::COPY_BYTES_PER_ROW_ALIGNMENT)
            * wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
        let readback = |label| {
            device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: u64::from(row) * u64::from(size),
                usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            })
        };
        let (face_buf, depth_buf) = (readback("face ids"), readback("depths"));
        let mut encoder = device.create_command_encoder(&Default::default());
        {
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("sketch buffers"),
                color_attachments: &[
                    Some(wgpu::RenderPassColorAttachment {
                        view: &face_view,
                        depth_slice: None,
                        resolve_target: None,
                        ops: wgpu::Operations {
                            load: wgpu::LoadOp::Clear(wgpu::Color::TRANSPARENT),
                            store: wgpu::StoreOp::Store,
                        },
                    }),
                    Some(wgpu::RenderPassColorAttachment {
                        view: &depth_view,
                        depth_slice: None,
                        resolve_target: None,
                        ops: wgpu::Operations {
                            load: wgpu::LoadOp::Clear(wgpu::Color {
                                r: f64::INFINITY,
                                g: 0.0,
                                b: 0.0,
                                a: 0.0,
                            }),
                            store: wgpu::StoreOp::Store,
                        },
                    }),
                ],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &zbuf_view,
                    depth_ops: Some(wgpu::Operations {
                        load: wgpu::LoadOp::Clear(1.0),
                        store: wgpu::StoreOp::Discard,
                    }),
                    stencil_ops: None,
                }),
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            if !corners.is_empty() {
                let vertices = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
                    label: Some("corners"),
                    contents: bytemuck::cast_slice(corners),
                    usage: wgpu::BufferUsages::VERTEX,
                });
                pass.set_pipeline(&self.pipeline);
                pass.set_vertex_buffer(0, vertices.slice(..));
                // The corner count fits u32: faces are addressed by u32 ids.
                pass.draw(0..corners.len() as u32, 0..1);
            }
        }
        for (tex, buf) in [(&face_tex, &face_buf), (&depth_tex, &depth_buf)] {
            encoder.copy_texture_to_buffer(
                tex.as_image_copy(),
                wgpu::TexelCopyBufferInfo {
                    buffer: buf,
                    layout: wgpu::TexelCopyBufferLayout {
                        offset: 0,
                        bytes_per_row: Some(row),
                        rows_per_image: Some(size),
                    },
                },
                extent,
            );
        }
        self.queue.submit([encoder.finish()]);
        let faces = read_back(device, &face_buf, size, row, u32::from_ne_bytes)?;
        let depths = read_back(device, &depth_buf, size, row, f32::from_ne_bytes)?;
        if let Some(e) = pollster::block_on(oom.pop()) {
            return Err(SketchError::Gpu(e.to_string()));
        }
        if let Some(e) = pollster::block_on(scope.pop()) {
            return Err(SketchError::Gpu(e.to_string()));
        }
        Ok((faces, depths))
    }
}

fn build_pipeline(device: &wgpu::Device) -> wgpu::RenderPipeline {
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("sketch buffers"),
        source: wgpu::ShaderSource::Wgsl(SHADER.into()),
    });
    let attributes = wgpu::vertex_attr_array![0 => Float32x4, 1 => Float32, 2 => Uint32];
    let target = |format| {
        Some(wgpu::ColorTargetState {
            format,
            blend: None,
            write_mask: wgpu::ColorWrites::ALL,
        })
    };
    device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
        label: Some("sketch buffers"),
        layout: None,
        vertex: wgpu::VertexState {
            module: &module,
            entry_point: Some("vs_main"),
            compilation_options: Default::default(),
            buffers: &[Some(wgpu::VertexBufferLayout {
                array_stride: std::mem::size_of::<Corner>() as u64,
                step_mode: wgpu::VertexStepMode::Vertex,
                attributes: &attributes,
            })],
        },
        // Two-sided: winding is not trusted.
        primitive: wgpu::PrimitiveState {
            cull_mode: None,
            ..Default::default()
        },
        depth_stencil: Some(wgpu::DepthStencilState {
            format: wgpu::TextureFormat::Depth32Float,
            depth_write_enabled: Some(true),
            depth_compare: Some(wgpu::CompareFunction::Less),
            stencil: Default::default(),
            bias: Default::default(),
        }),
        multisample: Default::default(),
        fragment: Some(wgpu::FragmentState {
            module: &module,
            entry_point: Some("fs_main"),
            compilation_options: Default::default(),
            targets: &[
                target(wgpu::TextureFormat::R32Uint),
                target(wgpu::TextureFormat::R32Float),
            ],
        }),
        multiview_mask: None,
        cache: None,
    })
}

/// Maps a readback buffer and unpads its rows into `size * size` values.
fn read_back<T>(
    device: &wgpu::Device,
    buffer: &wgpu::Buffer,
    size: u32,
    row: u32,
    from: fn([u8; 4]) -> T,
) -> Result<Vec<T>, SketchError> {
    let slice = buffer.slice(..);
    let (tx, rx) = mpsc::channel();
    slice.map_async(wgpu::MapMode::Read, move |r| {
        // The receiver waits below; a send can only fail if it is gone, which it is not.
        let _ = tx.send(r);
    });
    device
        .poll(wgpu::PollType::wait_indefinitely())
        .map_err(|e| SketchError::Gpu(e.to_string()))?;
    rx.recv()
        .map_err(|e| SketchError::Gpu(e.to_string()))?
        .map_err(|e| SketchError::Gpu(e.to_string()))?;
    let data = slice
        .get_mapped_range()
        .map_err(|e| SketchError::Gpu(e.to_string()))?;
    let (n, row) = (size as usize, row as usize);
    let mut out = Vec::with_capacity(n * n);
    for y in 0..n {
        for px in data[y * row..y * row + 4 * n].chunks_exact(4) {
            out.push(from([px[0], px[1], px[2], px[3]]));
        }
    }
    drop(data);
    buffer.unmap();
    Ok(out)
}

impl Renderer for WgpuRenderer {
    fn render(
        &self,
        vertices: &[Vec3],
        faces: &[[u32; 3]],
        camera: &Camera,
        size: u32,
    ) -> Result<RenderBuffers, SketchError> {
        check_size(size)?;
        check_mesh(vertices, faces)?;
        let view_matrix = camera.view_matrix();
        let projection = Mat4::perspective_rh(FOV_Y_DEG.to_radians(), 1.0, NEAR, FAR);
        let view: Vec<Vec3> = vertices
            .iter()
            .map(|&v| view_matrix.transform_point3(v))
            .collect();
        let mut corners = Vec::with_capacity(faces.len() * 3);
        for (id, f) in faces.iter().enumerate() {
            let Ok(face) = u32::try_from(id + 1) else {
                break;
            };
            // Same rule as the CPU renderer: faces reaching nearer than NEAR are skipped
            // whole rather than clipped, so both renderers see the same faces.
            if f.iter().any(|&i| -view[i as usize].z < NEAR) {
                continue;
            }
            for &i in f {
                let v = view[i as usize];
                corners.push(Corner {
                    clip: (projection * v.extend(1.0)).to_array(),
                    depth: -v.z,
                    face,
                });
            }
        }
        let (ids, depths) = self.draw(&corners, size)?;
        let face_id: Vec<Option<u32>> = ids.iter().map(|&f| f.checked_sub(1)).collect();
        let depth = face_id
            .iter()
            .zip(depths)
            .map(|(f, d)| if f.is_some() { d } else { f32::INFINITY })
            .collect();
        Ok(RenderBuffers::from_faces(
            size,
            depth,
            face_id,
            &view_face_normals(&view, faces),
        ))
    }
}

/// The renderer a program should use: the GPU when one is found, else the CPU.
#[derive(Debug)]
pub enum AutoRenderer {
    /// A wgpu device was found.
    Gpu(WgpuRenderer),
    /// No usable adapter; the reference CPU renderer.
    Cpu(CpuRenderer),
}

impl AutoRenderer {
    /// Tries the GPU once. Returns the renderer and, when it fell back to the CPU, why, so
    /// the program can say so once.
    pub fn detect() -> (AutoRenderer, Option<SketchError>) {
        match WgpuRenderer::new() {
            Ok(gpu) => (AutoRenderer::Gpu(gpu), None),
            Err(e) => (AutoRenderer::Cpu(CpuRenderer), Some(e)),
        }
    }

    /// A short description: `gpu: <adapter>` or `cpu`.
    pub fn describe(&self) -> String {
        match self {
            AutoRenderer::Gpu(g) => format!("gpu: {}", g.adapter()),
            AutoRenderer::Cpu(_) => "cpu".to_owned(),
        }
    }
}

impl Renderer for AutoRenderer {
    fn render(
        &self,
        vertices: &[Vec3],
        faces: &[[u32; 3]],
        camera: &Camera,
        size: u32,
    ) -> Result<RenderBuffers, SketchError> {
        match self {
            AutoRenderer::Gpu(g) => g.render(vertices, faces, camera, size),
            AutoRenderer::Cpu(c) => c.render(vertices, faces, camera, size),
        }
    }
}
