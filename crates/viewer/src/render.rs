//! GPU rendering with wgpu: the pipelines (thick lines and discs, lit meshes, mask overlay),
//! an offscreen target with read-back, and the headless device (lavapipe / GL fallback).

use crate::camera::ViewCamera;
use crate::error::{Result, ViewerError};
use crate::scene::{DrawList, LineInst, MeshVertex};
use image::RgbaImage;
use wgpu::util::DeviceExt;

/// WGSL sources, each a full module (common camera code + the pipeline's own code).
pub fn shader_sources() -> [(&'static str, String); 3] {
    let common = include_str!("shaders/common.wgsl");
    [
        (
            "lines",
            format!("{common}\n{}", include_str!("shaders/lines.wgsl")),
        ),
        (
            "mesh",
            format!("{common}\n{}", include_str!("shaders/mesh.wgsl")),
        ),
        (
            "image",
            format!("{common}\n{}", include_str!("shaders/image.wgsl")),
        ),
    ]
}

/// Depth format of every target.
pub const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;
/// Colour format of offscreen targets (sRGB: the shaders output linear colour).
pub const OFFSCREEN_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8UnormSrgb;

/// A device and queue with a description of the adapter.
#[derive(Debug)]
pub struct Gpu {
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    /// `name (backend, type)` of the adapter.
    pub adapter: String,
}

fn adapter_text(info: &wgpu::AdapterInfo) -> String {
    format!("{} ({:?}, {:?})", info.name, info.backend, info.device_type)
}

impl Gpu {
    /// A headless device: `WGPU_BACKEND` if set, else Vulkan (lavapipe on a machine without a
    /// GPU), then GL through EGL.
    pub fn headless() -> Result<Self> {
        let order: Vec<wgpu::Backends> = match wgpu::Backends::from_env() {
            Some(b) => vec![b],
            None => vec![wgpu::Backends::VULKAN, wgpu::Backends::GL],
        };
        let mut tried = Vec::new();
        for backends in order {
            let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
            desc.backends = backends;
            let instance = wgpu::Instance::new(desc);
            let adapter =
                pollster::block_on(instance.request_adapter(&wgpu::RequestAdapterOptions {
                    power_preference: wgpu::PowerPreference::HighPerformance,
                    force_fallback_adapter: false,
                    compatible_surface: None,
                    apply_limit_buckets: false,
                }));
            let adapter = match adapter {
                Ok(a) => a,
                Err(e) => {
                    tried.push(format!("{backends:?}: {e}"));
                    continue;
                }
            };
            let info = adapter.get_info();
            let limits =
                wgpu::Limits::downlevel_webgl2_defaults().using_resolution(adapter.limits());
            match pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
                label: Some("ipet-render"),
                required_features: wgpu::Features::empty(),
                required_limits: limits,
                experimental_features: wgpu::ExperimentalFeatures::disabled(),
                memory_hints: wgpu::MemoryHints::Performance,
                trace: wgpu::Trace::Off,
            })) {
                Ok((device, queue)) => {
                    return Ok(Self {
                        device,
                        queue,
                        adapter: adapter_text(&info),
                    })
                }
                Err(e) => tried.push(format!("{}: {e}", adapter_text(&info))),
            }
        }
        Err(ViewerError::NoAdapter(tried.join("; ")))
    }
}

/// Colour + depth textures of one size, and a buffer to read the colour back.
#[derive(Debug)]
pub struct Offscreen {
    pub color: wgpu::Texture,
    pub color_view: wgpu::TextureView,
    pub depth_view: wgpu::TextureView,
    readback: wgpu::Buffer,
    /// Width, height (pixels).
    pub size: [u32; 2],
    padded_bpr: u32,
}

impl Offscreen {
    /// Targets of `size` in `format` (extra usages for sampling in the viewer).
    pub fn new(
        device: &wgpu::Device,
        size: [u32; 2],
        format: wgpu::TextureFormat,
        extra: wgpu::TextureUsages,
    ) -> Self {
        let extent = wgpu::Extent3d {
            width: size[0].max(1),
            height: size[1].max(1),
            depth_or_array_layers: 1,
        };
        let color = device.create_texture(&wgpu::TextureDescriptor {
            label: Some("ipet-color"),
            size: extent,
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT | wgpu::TextureUsages::COPY_SRC | extra,
            view_formats: &[],
        });
        let depth = device.create_texture(&wgpu::TextureDescriptor {
            label: Some("ipet-depth"),
            size: extent,
            mip_level_count: 1,
            sample_count: 1,
            dimension: wgpu::TextureDimension::D2,
            format: DEPTH_FORMAT,
            usage: wgpu::TextureUsages::RENDER_ATTACHMENT,
            view_formats: &[],
        });
        let padded_bpr = (extent.width * 4).div_ceil(256) * 256;
        let readback = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("ipet-readback"),
            size: padded_bpr as u64 * extent.height as u64,
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        Self {
            color_view: color.create_view(&wgpu::TextureViewDescriptor::default()),
            depth_view: depth.create_view(&wgpu::TextureViewDescriptor::default()),
            color,
            readback,
            size: [extent.width, extent.height],
            padded_bpr,
        }
    }

    /// Copy the colour target to the read-back buffer (call before submitting `encoder`).
    pub fn copy_out(&self, encoder: &mut wgpu::CommandEncoder) {
        encoder.copy_texture_to_buffer(
            wgpu::TexelCopyTextureInfo {
                texture: &self.color,
                mip_level: 0,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            wgpu::TexelCopyBufferInfo {
                buffer: &self.readback,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(self.padded_bpr),
                    rows_per_image: Some(self.size[1]),
                },
            },
            wgpu::Extent3d {
                width: self.size[0],
                height: self.size[1],
                depth_or_array_layers: 1,
            },
        );
    }

    /// Map the read-back buffer and return the image (after `copy_out` was submitted).
    pub fn read(&self, device: &wgpu::Device) -> Result<RgbaImage> {
        let slice = self.readback.slice(..);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| ViewerError::Gpu(format!("poll failed: {e}")))?;
        rx.recv()
            .map_err(|e| ViewerError::Gpu(format!("read-back lost: {e}")))?
            .map_err(|e| ViewerError::Gpu(format!("read-back failed: {e}")))?;
        let mut out = Vec::with_capacity((self.size[0] * self.size[1] * 4) as usize);
        {
            let data = slice
                .get_mapped_range()
                .map_err(|e| ViewerError::Gpu(format!("read-back map failed: {e:?}")))?;
            let row = (self.size[0] * 4) as usize;
            for y in 0..self.size[1] as usize {
                let s = y * self.padded_bpr as usize;
                out.extend_from_slice(&data[s..s + row]);
            }
        }
        self.readback.unmap();
        RgbaImage::from_raw(self.size[0], self.size[1], out)
            .ok_or_else(|| ViewerError::Gpu("read-back size mismatch".into()))
    }
}

struct Grown {
    buf: wgpu::Buffer,
    cap: u64,
    usage: wgpu::BufferUsages,
    label: &'static str,
}

impl Grown {
    fn new(device: &wgpu::Device, usage: wgpu::BufferUsages, label: &'static str) -> Self {
        let cap = 4096;
        Self {
            buf: device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: cap,
                usage: usage | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            }),
            cap,
            usage,
            label,
        }
    }

    fn write(&mut self, device: &wgpu::Device, queue: &wgpu::Queue, data: &[u8]) {
        let need = (data.len() as u64).max(4).next_multiple_of(4);
        if need > self.cap {
            self.cap = need.next_power_of_two();
            self.buf = device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(self.label),
                size: self.cap,
                usage: self.usage | wgpu::BufferUsages::COPY_DST,
                mapped_at_creation: false,
            });
        }
        if !data.is_empty() {
            queue.write_buffer(&self.buf, 0, data);
        }
    }
}

impl std::fmt::Debug for Grown {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Grown({}, {} bytes)", self.label, self.cap)
    }
}

/// Pipelines and buffers for one colour format.
#[derive(Debug)]
pub struct SceneRenderer {
    format: wgpu::TextureFormat,
    lines: wgpu::RenderPipeline,
    mesh: wgpu::RenderPipeline,
    image: wgpu::RenderPipeline,
    cam_buf: wgpu::Buffer,
    cam_bg: wgpu::BindGroup,
    overlay_bgl: wgpu::BindGroupLayout,
    overlay_buf: wgpu::Buffer,
    overlay: Option<(wgpu::Texture, wgpu::BindGroup, [u32; 2])>,
    sampler: wgpu::Sampler,
    line_buf: Grown,
    vert_buf: Grown,
    index_buf: Grown,
}

impl SceneRenderer {
    /// Build the pipelines for targets of `format` (non-sRGB formats get sRGB encoding in
    /// the shader).
    pub fn new(device: &wgpu::Device, format: wgpu::TextureFormat) -> Self {
        let [(_, lines_src), (_, mesh_src), (_, image_src)] = shader_sources();
        let module = |label: &str, src: String| {
            device.create_shader_module(wgpu::ShaderModuleDescriptor {
                label: Some(label),
                source: wgpu::ShaderSource::Wgsl(src.into()),
            })
        };
        let lines_mod = module("lines", lines_src);
        let mesh_mod = module("mesh", mesh_src);
        let image_mod = module("image", image_src);
        let cam_bgl = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("camera"),
            entries: &[wgpu::BindGroupLayoutEntry {
                binding: 0,
                visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
                ty: wgpu::BindingType::Buffer {
                    ty: wgpu::BufferBindingType::Uniform,
                    has_dynamic_offset: false,
                    min_binding_size: None,
                },
                count: None,
            }],
        });
        let overlay_bgl = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("overlay"),
            entries: &[
                wgpu::BindGroupLayoutEntry {
                    binding: 0,
                    visibility: wgpu::ShaderStages::VERTEX_FRAGMENT,
                    ty: wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Uniform,
                        has_dynamic_offset: false,
                        min_binding_size: None,
                    },
                    count: None,
                },
                wgpu::BindGroupLayoutEntry {
                    binding: 1,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Texture {
                        sample_type: wgpu::TextureSampleType::Float { filterable: true },
                        view_dimension: wgpu::TextureViewDimension::D2,
                        multisampled: false,
                    },
                    count: None,
                },
                wgpu::BindGroupLayoutEntry {
                    binding: 2,
                    visibility: wgpu::ShaderStages::FRAGMENT,
                    ty: wgpu::BindingType::Sampler(wgpu::SamplerBindingType::Filtering),
                    count: None,
                },
            ],
        });
        let layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("scene"),
            bind_group_layouts: &[Some(&cam_bgl)],
            immediate_size: 0,
        });
        let image_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("image"),
            bind_group_layouts: &[Some(&cam_bgl), Some(&overlay_bgl)],
            immediate_size: 0,
        });
        let target = [Some(wgpu::ColorTargetState {
            format,
            blend: Some(wgpu::BlendState::ALPHA_BLENDING),
            write_mask: wgpu::ColorWrites::ALL,
        })];
        let depth = |write: bool, compare: wgpu::CompareFunction| {
            Some(wgpu::DepthStencilState {
                format: DEPTH_FORMAT,
                depth_write_enabled: Some(write),
                depth_compare: Some(compare),
                stencil: wgpu::StencilState::default(),
                bias: wgpu::DepthBiasState::default(),
            })
        };
        let line_attrs = wgpu::vertex_attr_array![0 => Float32x4, 1 => Float32x4, 2 => Float32x4, 3 => Float32x4];
        let lines = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("lines"),
            layout: Some(&layout),
            vertex: wgpu::VertexState {
                module: &lines_mod,
                entry_point: Some("vs_main"),
                compilation_options: Default::default(),
                buffers: &[Some(wgpu::VertexBufferLayout {
                    array_stride: std::mem::size_of::<LineInst>() as u64,
                    step_mode: wgpu::VertexStepMode::Instance,
                    attributes: &line_attrs,
                })],
            },
            primitive: wgpu::PrimitiveState::default(),
            depth_stencil: depth(true, wgpu::CompareFunction::LessEqual),
            multisample: wgpu::MultisampleState::default(),
            fragment: Some(wgpu::FragmentState {
                module: &lines_mod,
                entry_point: Some("fs_main"),
                compilation_options: Default::default(),
                targets: &target,
            }),
            multiview_mask: None,
            cache: None,
        });
        let mesh_attrs = wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3, 2 => Float32x4];
        let mesh = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("mesh"),
            layout: Some(&layout),
            vertex: wgpu::VertexState {
                module: &mesh_mod,
                entry_point: Some("vs_main"),
                compilation_options: Default::default(),
                buffers: &[Some(wgpu::VertexBufferLayout {
                    array_stride: std::mem::size_of::<MeshVertex>() as u64,
                    step_mode: wgpu::VertexStepMode::Vertex,
                    attributes: &mesh_attrs,
                })],
            },
            primitive: wgpu::PrimitiveState::default(),
            depth_stencil: depth(true, wgpu::CompareFunction::Less),
            multisample: wgpu::MultisampleState::default(),
            fragment: Some(wgpu::FragmentState {
                module: &mesh_mod,
                entry_point: Some("fs_main"),
                compilation_options: Default::default(),
                targets: &target,
            }),
            multiview_mask: None,
            cache: None,
        });
        let image = device.create_render_pipeline(&wgpu::RenderPipelineDescriptor {
            label: Some("image"),
            layout: Some(&image_layout),
            vertex: wgpu::VertexState {
                module: &image_mod,
                entry_point: Some("vs_main"),
                compilation_options: Default::default(),
                buffers: &[],
            },
            primitive: wgpu::PrimitiveState::default(),
            depth_stencil: depth(false, wgpu::CompareFunction::Always),
            multisample: wgpu::MultisampleState::default(),
            fragment: Some(wgpu::FragmentState {
                module: &image_mod,
                entry_point: Some("fs_main"),
                compilation_options: Default::default(),
                targets: &target,
            }),
            multiview_mask: None,
            cache: None,
        });
        let cam_buf = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("camera"),
            size: 128,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let cam_bg = device.create_bind_group(&wgpu::BindGroupDescriptor {
            label: Some("camera"),
            layout: &cam_bgl,
            entries: &[wgpu::BindGroupEntry {
                binding: 0,
                resource: cam_buf.as_entire_binding(),
            }],
        });
        let overlay_buf = device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some("overlay"),
            contents: bytemuck::cast_slice(&[0.0f32; 8]),
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        });
        // bilinear: the shader's 0.5 threshold then draws the mask's contour between cell
        // centres (a smooth outline at the output's resolution, not 8-px blocks)
        let sampler = device.create_sampler(&wgpu::SamplerDescriptor {
            label: Some("overlay"),
            mag_filter: wgpu::FilterMode::Linear,
            min_filter: wgpu::FilterMode::Linear,
            address_mode_u: wgpu::AddressMode::ClampToEdge,
            address_mode_v: wgpu::AddressMode::ClampToEdge,
            ..Default::default()
        });
        Self {
            format,
            lines,
            mesh,
            image,
            cam_buf,
            cam_bg,
            overlay_bgl,
            overlay_buf,
            overlay: None,
            sampler,
            line_buf: Grown::new(device, wgpu::BufferUsages::VERTEX, "lines"),
            vert_buf: Grown::new(device, wgpu::BufferUsages::VERTEX, "mesh-vertices"),
            index_buf: Grown::new(device, wgpu::BufferUsages::INDEX, "mesh-indices"),
        }
    }

    /// Colour format the pipelines were built for.
    pub fn format(&self) -> wgpu::TextureFormat {
        self.format
    }

    /// Upload `list` and record one render pass into `color`/`depth`.
    #[allow(clippy::too_many_arguments)]
    pub fn encode(
        &mut self,
        device: &wgpu::Device,
        queue: &wgpu::Queue,
        encoder: &mut wgpu::CommandEncoder,
        color: &wgpu::TextureView,
        depth: &wgpu::TextureView,
        cam: &ViewCamera,
        list: &DrawList,
    ) {
        let u = cam.uniform(!self.format.is_srgb());
        queue.write_buffer(&self.cam_buf, 0, bytemuck::cast_slice(&u));
        self.line_buf
            .write(device, queue, bytemuck::cast_slice(&list.lines));
        self.vert_buf
            .write(device, queue, bytemuck::cast_slice(&list.mesh_vertices));
        self.index_buf
            .write(device, queue, bytemuck::cast_slice(&list.mesh_indices));
        if let Some(m) = &list.mask {
            let size = [m.width.max(1), m.height.max(1)];
            let remake = !matches!(&self.overlay, Some((_, _, s)) if *s == size);
            if remake {
                let tex = device.create_texture(&wgpu::TextureDescriptor {
                    label: Some("mask"),
                    size: wgpu::Extent3d {
                        width: size[0],
                        height: size[1],
                        depth_or_array_layers: 1,
                    },
                    mip_level_count: 1,
                    sample_count: 1,
                    dimension: wgpu::TextureDimension::D2,
                    format: wgpu::TextureFormat::R8Unorm,
                    usage: wgpu::TextureUsages::TEXTURE_BINDING | wgpu::TextureUsages::COPY_DST,
                    view_formats: &[],
                });
                let view = tex.create_view(&wgpu::TextureViewDescriptor::default());
                let bg = device.create_bind_group(&wgpu::BindGroupDescriptor {
                    label: Some("overlay"),
                    layout: &self.overlay_bgl,
                    entries: &[
                        wgpu::BindGroupEntry {
                            binding: 0,
                            resource: self.overlay_buf.as_entire_binding(),
                        },
                        wgpu::BindGroupEntry {
                            binding: 1,
                            resource: wgpu::BindingResource::TextureView(&view),
                        },
                        wgpu::BindGroupEntry {
                            binding: 2,
                            resource: wgpu::BindingResource::Sampler(&self.sampler),
                        },
                    ],
                });
                self.overlay = Some((tex, bg, size));
            }
            if let Some((tex, _, _)) = &self.overlay {
                // 0/1 mask values to 0/255.
                let bytes: Vec<u8> = m
                    .data
                    .iter()
                    .map(|&v| if v > 0 { 255 } else { 0 })
                    .collect();
                queue.write_texture(
                    wgpu::TexelCopyTextureInfo {
                        texture: tex,
                        mip_level: 0,
                        origin: wgpu::Origin3d::ZERO,
                        aspect: wgpu::TextureAspect::All,
                    },
                    &bytes,
                    wgpu::TexelCopyBufferLayout {
                        offset: 0,
                        bytes_per_row: Some(size[0]),
                        rows_per_image: Some(size[1]),
                    },
                    wgpu::Extent3d {
                        width: size[0],
                        height: size[1],
                        depth_or_array_layers: 1,
                    },
                );
            }
            let mut ov = [0.0f32; 8];
            ov[..4].copy_from_slice(&m.rect);
            ov[4..].copy_from_slice(&m.color);
            queue.write_buffer(&self.overlay_buf, 0, bytemuck::cast_slice(&ov));
        }
        let mut c = list.clear;
        if !self.format.is_srgb() {
            // The shaders encode sRGB themselves for non-sRGB targets; the clear colour too.
            let enc = |x: f32| {
                if x <= 0.0031308 {
                    x * 12.92
                } else {
                    1.055 * x.powf(1.0 / 2.4) - 0.055
                }
            };
            c = [enc(c[0]), enc(c[1]), enc(c[2]), c[3]];
        }
        let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
            label: Some("scene"),
            color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                view: color,
                depth_slice: None,
                resolve_target: None,
                ops: wgpu::Operations {
                    load: wgpu::LoadOp::Clear(wgpu::Color {
                        r: c[0] as f64,
                        g: c[1] as f64,
                        b: c[2] as f64,
                        a: c[3] as f64,
                    }),
                    store: wgpu::StoreOp::Store,
                },
            })],
            depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                view: depth,
                depth_ops: Some(wgpu::Operations {
                    load: wgpu::LoadOp::Clear(1.0),
                    store: wgpu::StoreOp::Store,
                }),
                stencil_ops: None,
            }),
            timestamp_writes: None,
            occlusion_query_set: None,
            multiview_mask: None,
        });
        pass.set_bind_group(0, &self.cam_bg, &[]);
        if list.mask.is_some() {
            if let Some((_, bg, _)) = &self.overlay {
                pass.set_pipeline(&self.image);
                pass.set_bind_group(1, bg, &[]);
                pass.draw(0..6, 0..1);
            }
        }
        if !list.mesh_indices.is_empty() {
            pass.set_pipeline(&self.mesh);
            pass.set_vertex_buffer(0, self.vert_buf.buf.slice(..));
            pass.set_index_buffer(self.index_buf.buf.slice(..), wgpu::IndexFormat::Uint32);
            pass.draw_indexed(0..list.mesh_indices.len() as u32, 0, 0..1);
        }
        if !list.lines.is_empty() {
            pass.set_pipeline(&self.lines);
            pass.set_vertex_buffer(0, self.line_buf.buf.slice(..));
            pass.draw(0..6, 0..list.lines.len() as u32);
        }
    }
}

/// A headless renderer: device, pipelines and an offscreen target.
#[derive(Debug)]
pub struct Headless {
    pub gpu: Gpu,
    renderer: SceneRenderer,
    target: Option<Offscreen>,
}

impl Headless {
    /// Create the device (see [`Gpu::headless`]) and the pipelines.
    pub fn new() -> Result<Self> {
        let gpu = Gpu::headless()?;
        let renderer = SceneRenderer::new(&gpu.device, OFFSCREEN_FORMAT);
        Ok(Self {
            gpu,
            renderer,
            target: None,
        })
    }

    /// The adapter in use.
    pub fn adapter(&self) -> &str {
        &self.gpu.adapter
    }

    /// Render `list` through `cam` at `cam.size` and read the image back.
    pub fn render(&mut self, cam: &ViewCamera, list: &DrawList) -> Result<RgbaImage> {
        self.render_with(cam, list, |_, _, _, _| {})
    }

    /// Like [`Headless::render`], calling `after` to record more passes (labels) into the
    /// same target before it is read back.
    pub fn render_with(
        &mut self,
        cam: &ViewCamera,
        list: &DrawList,
        after: impl FnOnce(&Gpu, &mut wgpu::CommandEncoder, &wgpu::TextureView, [u32; 2]),
    ) -> Result<RgbaImage> {
        let size = cam.size;
        if !matches!(&self.target, Some(t) if t.size == size) {
            self.target = Some(Offscreen::new(
                &self.gpu.device,
                size,
                OFFSCREEN_FORMAT,
                wgpu::TextureUsages::empty(),
            ));
        }
        let Some(target) = &self.target else {
            return Err(ViewerError::Gpu("no render target".into()));
        };
        let mut enc = self
            .gpu
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("frame"),
            });
        self.renderer.encode(
            &self.gpu.device,
            &self.gpu.queue,
            &mut enc,
            &target.color_view,
            &target.depth_view,
            cam,
            list,
        );
        after(&self.gpu, &mut enc, &target.color_view, size);
        target.copy_out(&mut enc);
        self.gpu.queue.submit([enc.finish()]);
        target.read(&self.gpu.device)
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn every_shader_parses_and_validates_with_naga() {
        for (name, src) in shader_sources() {
            let module = naga::front::wgsl::parse_str(&src)
                .unwrap_or_else(|e| panic!("{name}.wgsl: {}", e.emit_to_string(&src)));
            let mut v = naga::valid::Validator::new(
                naga::valid::ValidationFlags::all(),
                naga::valid::Capabilities::default(),
            );
            let info = v.validate(&module);
            assert!(info.is_ok(), "{name}.wgsl: {:?}", info.err());
            let entries: Vec<&str> = module
                .entry_points
                .iter()
                .map(|e| e.name.as_str())
                .collect();
            assert_eq!(entries, ["vs_main", "fs_main"], "{name}.wgsl entry points");
        }
    }
}
