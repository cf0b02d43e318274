//! The GPU side: adapter choice, the two pipelines (lit instanced meshes, unlit lines), MSAA, a
//! render target the studio shows as a texture and the recorder reads back to RGBA.

use super::camera::OrbitCamera;
use super::draw::{DrawList, Instance, LineVertex, MeshId, palette};
use super::primitives::{GpuMesh, MeshVertex, cone, cylinder, sphere};
use crate::scene::SceneStatic;
use bytemuck::{Pod, Zeroable};
use std::fmt;
use wgpu::util::DeviceExt;

/// The colour format of every target where the adapter can view a texture in another format
/// (`DownlevelFlags::VIEW_FORMATS`: Vulkan, Metal, DX12): 8-bit sRGB, so the shaders work in
/// linear light and the hardware encodes; the studio shows the same bytes through a plain
/// `Rgba8Unorm` view.
pub const COLOR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8UnormSrgb;
/// The colour format on a downlevel adapter (OpenGL, GLES, WebGL2: no view formats): plain
/// 8-bit, the shaders encoding sRGB themselves (the `srgb_encode` override of shaders/*.wgsl)
/// and the clear colour given encoded. The bytes are the same sRGB bytes; blending and the MSAA
/// resolve then work on encoded values (docs/recording.md says what that changes).
pub const DOWNLEVEL_COLOR_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Rgba8Unorm;
const DEPTH_FORMAT: wgpu::TextureFormat = wgpu::TextureFormat::Depth32Float;

#[derive(Debug)]
pub enum RenderError {
    /// No adapter at all (no GPU and no software Vulkan/GL driver).
    NoAdapter(String),
    Device(String),
    /// The requested image is empty or beyond the device's texture limit.
    BadSize {
        width: u32,
        height: u32,
        max: u32,
    },
    Readback(String),
}

impl fmt::Display for RenderError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NoAdapter(why) => write!(
                f,
                "no graphics adapter ({why}); without a GPU install Mesa's lavapipe (Debian package mesa-vulkan-drivers) or Mesa's OpenGL (libegl1, libegl-mesa0, libgl1-mesa-dri)"
            ),
            Self::Device(why) => write!(f, "the graphics device could not be opened: {why}"),
            Self::BadSize { width, height, max } => write!(
                f,
                "image size {width}x{height} is not drawable (each side 1..={max} pixels)"
            ),
            Self::Readback(why) => write!(f, "reading the rendered image back failed: {why}"),
        }
    }
}

impl std::error::Error for RenderError {}

/// An opened device and what it is.
pub struct Gpu {
    pub adapter: wgpu::Adapter,
    pub device: wgpu::Device,
    pub queue: wgpu::Queue,
    pub info: wgpu::AdapterInfo,
    /// The device's validation errors, kept (not wgpu's default panic) where this program
    /// opened the device ([`Gpu::headless`]); a window's device keeps its owner's handler.
    pub errors: Option<std::sync::Arc<std::sync::Mutex<Vec<String>>>>,
}

impl Gpu {
    /// Open the best adapter for offscreen work: a discrete or integrated GPU where there is
    /// one, else a software one (lavapipe, llvmpipe). `WGPU_BACKEND` and `WGPU_ADAPTER_NAME`
    /// override the choice as in every wgpu program.
    pub fn headless() -> Result<Self, RenderError> {
        Self::headless_on(desc_backends())
    }

    /// [`Gpu::headless`] among the adapters of `requested` only (the tests: the same frame on
    /// GL and on Vulkan).
    pub fn headless_on(requested: wgpu::Backends) -> Result<Self, RenderError> {
        // Vulkan (and Metal, DX12) first; GL only where none of those has an adapter, since
        // opening GL also probes the windowing platforms of the machine.
        let mut adapters = Vec::new();
        let mut _instance = None;
        for backends in [
            requested & wgpu::Backends::PRIMARY,
            requested & wgpu::Backends::SECONDARY,
        ] {
            if backends.is_empty() {
                continue;
            }
            let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
            desc.backends = backends;
            let instance = wgpu::Instance::new(desc);
            adapters = pollster::block_on(instance.enumerate_adapters(backends));
            _instance = Some(instance);
            if !adapters.is_empty() {
                break;
            }
        }
        if adapters.is_empty() {
            return Err(RenderError::NoAdapter(format!(
                "none enumerated for backends {requested:?}"
            )));
        }
        let wanted = std::env::var("WGPU_ADAPTER_NAME")
            .ok()
            .map(|s| s.to_lowercase());
        // Rank: a named adapter first, then discrete > integrated > virtual > software; Vulkan
        // before GL on equal terms.
        let rank = |a: &wgpu::Adapter| {
            let i = a.get_info();
            let named = wanted
                .as_ref()
                .is_some_and(|w| i.name.to_lowercase().contains(w.as_str()));
            let kind = match i.device_type {
                wgpu::DeviceType::DiscreteGpu => 0,
                wgpu::DeviceType::IntegratedGpu => 1,
                wgpu::DeviceType::VirtualGpu => 2,
                wgpu::DeviceType::Cpu => 3,
                wgpu::DeviceType::Other => 4,
            };
            let backend = match i.backend {
                wgpu::Backend::Vulkan | wgpu::Backend::Metal | wgpu::Backend::Dx12 => 0,
                _ => 1,
            };
            (!named, kind, backend)
        };
        adapters.sort_by_key(rank);
        let adapter = adapters.remove(0);
        Self::open(adapter)
    }

    fn open(adapter: wgpu::Adapter) -> Result<Self, RenderError> {
        let info = adapter.get_info();
        let (device, queue) = pollster::block_on(adapter.request_device(&wgpu::DeviceDescriptor {
            label: Some("scolio"),
            required_limits: wgpu::Limits::downlevel_defaults().using_resolution(adapter.limits()),
            ..Default::default()
        }))
        .map_err(|e| RenderError::Device(format!("{} ({:?}): {e}", info.name, info.backend)))?;
        let errors = std::sync::Arc::new(std::sync::Mutex::new(Vec::new()));
        let sink = errors.clone();
        device.on_uncaptured_error(std::sync::Arc::new(move |e: wgpu::Error| {
            if let Ok(mut v) = sink.lock()
                && v.len() < 16
            {
                v.push(e.to_string());
            }
        }));
        Ok(Self {
            adapter,
            device,
            queue,
            info,
            errors: Some(errors),
        })
    }

    /// The validation errors since the last call, as one error naming the adapter.
    pub fn check(&self) -> Result<(), RenderError> {
        let Some(errors) = &self.errors else {
            return Ok(());
        };
        let taken = std::mem::take(&mut *errors.lock().unwrap_or_else(|e| e.into_inner()));
        match taken.first() {
            None => Ok(()),
            Some(first) => Err(RenderError::Device(format!(
                "{} ({:?}) refused the scene: {first}",
                self.info.name, self.info.backend
            ))),
        }
    }

    /// e.g. "llvmpipe (LLVM 15.0.6, 256 bits) (Vulkan, Cpu)".
    pub fn describe(&self) -> String {
        format!(
            "{} ({:?}, {:?}{})",
            self.info.name,
            self.info.backend,
            self.info.device_type,
            if self.info.driver.is_empty() {
                String::new()
            } else {
                format!(", {} {}", self.info.driver, self.info.driver_info)
            }
        )
    }

    /// Whether this adapter renders through the downlevel colour path: no view formats (GL).
    pub fn encodes_srgb_in_shader(&self) -> bool {
        !self
            .adapter
            .get_downlevel_capabilities()
            .flags
            .contains(wgpu::DownlevelFlags::VIEW_FORMATS)
    }

    /// The targets' colour format: [`COLOR_FORMAT`], or [`DOWNLEVEL_COLOR_FORMAT`] on an
    /// adapter without view formats.
    pub fn color_format(&self) -> wgpu::TextureFormat {
        if self.encodes_srgb_in_shader() {
            DOWNLEVEL_COLOR_FORMAT
        } else {
            COLOR_FORMAT
        }
    }

    /// 4x MSAA where the adapter supports it for our colour and depth formats, else none.
    pub fn sample_count(&self) -> u32 {
        let ok = |f: wgpu::TextureFormat| {
            self.adapter
                .get_texture_format_features(f)
                .flags
                .sample_count_supported(4)
        };
        if ok(self.color_format()) && ok(DEPTH_FORMAT) {
            4
        } else {
            1
        }
    }
}

fn desc_backends() -> wgpu::Backends {
    wgpu::Backends::from_env().unwrap_or(wgpu::Backends::all())
}

#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable)]
struct Globals {
    view_proj: [[f32; 4]; 4],
    eye: [f32; 4],
    key_light: [f32; 4],
}

struct UploadedMesh {
    vertices: wgpu::Buffer,
    indices: wgpu::Buffer,
    count: u32,
}

fn upload(device: &wgpu::Device, label: &str, mesh: &GpuMesh) -> UploadedMesh {
    UploadedMesh {
        vertices: device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(label),
            contents: bytemuck::cast_slice(&mesh.vertices),
            usage: wgpu::BufferUsages::VERTEX,
        }),
        indices: device.create_buffer_init(&wgpu::util::BufferInitDescriptor {
            label: Some(label),
            contents: bytemuck::cast_slice(&mesh.indices),
            usage: wgpu::BufferUsages::INDEX,
        }),
        count: mesh.indices.len() as u32,
    }
}

/// Where a frame is drawn: an MSAA colour buffer (when sampled), its single-sample resolve (the
/// texture the studio shows and the recorder reads) and a depth buffer.
pub struct RenderTarget {
    pub width: u32,
    pub height: u32,
    msaa: Option<wgpu::TextureView>,
    pub color: wgpu::Texture,
    pub color_view: wgpu::TextureView,
    /// The same pixels viewed as plain `Rgba8Unorm`: what a compositor that works on sRGB bytes
    /// (egui) samples, so the image is shown exactly as it is read back.
    pub display_view: wgpu::TextureView,
    depth: wgpu::TextureView,
}

impl RenderTarget {
    pub fn new(gpu: &Gpu, width: u32, height: u32, samples: u32) -> Result<Self, RenderError> {
        let max = gpu.device.limits().max_texture_dimension_2d;
        if width == 0 || height == 0 || width > max || height > max {
            return Err(RenderError::BadSize { width, height, max });
        }
        let size = wgpu::Extent3d {
            width,
            height,
            depth_or_array_layers: 1,
        };
        let texture = |label, format, samples, usage, view_formats: &[wgpu::TextureFormat]| {
            gpu.device.create_texture(&wgpu::TextureDescriptor {
                label: Some(label),
                size,
                mip_level_count: 1,
                sample_count: samples,
                dimension: wgpu::TextureDimension::D2,
                format,
                usage,
                view_formats,
            })
        };
        // Without view formats (GL) the texture is plain Rgba8Unorm already, holding sRGB bytes
        // the shaders encoded: its display view is the texture's own format.
        let format = gpu.color_format();
        let display_formats: &[wgpu::TextureFormat] = if gpu.encodes_srgb_in_shader() {
            &[]
        } else {
            &[wgpu::TextureFormat::Rgba8Unorm]
        };
        let color = texture(
            "scene colour",
            format,
            1,
            wgpu::TextureUsages::RENDER_ATTACHMENT
                | wgpu::TextureUsages::COPY_SRC
                | wgpu::TextureUsages::TEXTURE_BINDING,
            display_formats,
        );
        let msaa = (samples > 1).then(|| {
            texture(
                "scene colour (MSAA)",
                format,
                samples,
                wgpu::TextureUsages::RENDER_ATTACHMENT,
                &[],
            )
            .create_view(&Default::default())
        });
        let depth = texture(
            "scene depth",
            DEPTH_FORMAT,
            samples,
            wgpu::TextureUsages::RENDER_ATTACHMENT,
            &[],
        )
        .create_view(&Default::default());
        let color_view = color.create_view(&Default::default());
        let display_view = color.create_view(&wgpu::TextureViewDescriptor {
            format: Some(wgpu::TextureFormat::Rgba8Unorm),
            ..Default::default()
        });
        Ok(Self {
            width,
            height,
            msaa,
            color,
            color_view,
            display_view,
            depth,
        })
    }
}

/// An RGBA8 image (sRGB), rows top to bottom, no padding.
#[derive(Clone, Debug, PartialEq)]
pub struct RgbaImage {
    pub width: u32,
    pub height: u32,
    pub pixels: Vec<u8>,
}

/// The project's renderer: the patient's meshes and the unit primitives on the GPU, and the two
/// pipelines that draw a [`DrawList`].
pub struct SceneRenderer {
    samples: u32,
    mesh_pipeline_opaque: wgpu::RenderPipeline,
    mesh_pipeline_blend: wgpu::RenderPipeline,
    line_pipeline: wgpu::RenderPipeline,
    globals: wgpu::Buffer,
    bind_group: wgpu::BindGroup,
    scan: UploadedMesh,
    rings: Vec<UploadedMesh>,
    cylinder: UploadedMesh,
    cone: UploadedMesh,
    sphere: UploadedMesh,
    instances: wgpu::Buffer,
    instance_capacity: u64,
    lines: wgpu::Buffer,
    line_capacity: u64,
}

/// The globals' uniform buffer, its layout and its bind group (binding 0, both stages).
fn globals_binding(
    device: &wgpu::Device,
) -> (wgpu::Buffer, wgpu::BindGroupLayout, wgpu::BindGroup) {
    let globals = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("globals"),
        size: std::mem::size_of::<Globals>() as u64,
        usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    let layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
        label: Some("globals"),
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
    let bind_group = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("globals"),
        layout: &layout,
        entries: &[wgpu::BindGroupEntry {
            binding: 0,
            resource: globals.as_entire_binding(),
        }],
    });
    (globals, layout, bind_group)
}

/// A WGSL module: the shared sRGB helpers, then `body`.
fn wgsl(device: &wgpu::Device, label: &str, body: &str) -> wgpu::ShaderModule {
    let source = format!("{}{body}", include_str!("../../shaders/srgb.wgsl"));
    device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some(label),
        source: wgpu::ShaderSource::Wgsl(source.into()),
    })
}

/// What the scene's pipelines share: the layout, the target's format, the multisampling and
/// the shaders' override constants.
struct Pipelines<'a> {
    device: &'a wgpu::Device,
    layout: &'a wgpu::PipelineLayout,
    format: wgpu::TextureFormat,
    multisample: wgpu::MultisampleState,
    options: wgpu::PipelineCompilationOptions<'a>,
}

impl Pipelines<'_> {
    /// Instanced meshes, opaque or (`blend`) alpha-blended without depth writes.
    fn mesh(&self, shader: &wgpu::ShaderModule, blend: bool) -> wgpu::RenderPipeline {
        let vertex_attrs = wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x3];
        let instance_attrs = wgpu::vertex_attr_array![
            2 => Float32x4, 3 => Float32x4, 4 => Float32x4, 5 => Float32x4,
            6 => Float32x4, 7 => Float32x4, 8 => Float32x4, 9 => Float32x4
        ];
        let buffers = [
            Some(wgpu::VertexBufferLayout {
                array_stride: std::mem::size_of::<MeshVertex>() as u64,
                step_mode: wgpu::VertexStepMode::Vertex,
                attributes: &vertex_attrs,
            }),
            Some(wgpu::VertexBufferLayout {
                array_stride: std::mem::size_of::<Instance>() as u64,
                step_mode: wgpu::VertexStepMode::Instance,
                attributes: &instance_attrs,
            }),
        ];
        self.build(
            if blend { "mesh (blended)" } else { "mesh" },
            shader,
            &buffers,
            wgpu::PrimitiveState {
                topology: wgpu::PrimitiveTopology::TriangleList,
                // Blended surfaces show their front only, so a torso does not double up.
                cull_mode: None,
                ..Default::default()
            },
            !blend,
            blend.then_some(wgpu::BlendState::ALPHA_BLENDING),
        )
    }

    /// Coloured line segments, alpha-blended.
    fn lines(&self, shader: &wgpu::ShaderModule) -> wgpu::RenderPipeline {
        let line_attrs = wgpu::vertex_attr_array![0 => Float32x3, 1 => Float32x4];
        self.build(
            "lines",
            shader,
            &[Some(wgpu::VertexBufferLayout {
                array_stride: std::mem::size_of::<LineVertex>() as u64,
                step_mode: wgpu::VertexStepMode::Vertex,
                attributes: &line_attrs,
            })],
            wgpu::PrimitiveState {
                topology: wgpu::PrimitiveTopology::LineList,
                ..Default::default()
            },
            true,
            Some(wgpu::BlendState::ALPHA_BLENDING),
        )
    }

    /// A pipeline of `shader`'s vs_main and fs_main on the shared layout, depth-tested
    /// (LessEqual), writing depth where `depth_write`, blending with `blend`.
    fn build(
        &self,
        label: &str,
        shader: &wgpu::ShaderModule,
        buffers: &[Option<wgpu::VertexBufferLayout>],
        primitive: wgpu::PrimitiveState,
        depth_write: bool,
        blend: Option<wgpu::BlendState>,
    ) -> wgpu::RenderPipeline {
        self.device
            .create_render_pipeline(&wgpu::RenderPipelineDescriptor {
                label: Some(label),
                layout: Some(self.layout),
                vertex: wgpu::VertexState {
                    module: shader,
                    entry_point: Some("vs_main"),
                    compilation_options: Default::default(),
                    buffers,
                },
                primitive,
                depth_stencil: Some(wgpu::DepthStencilState {
                    format: DEPTH_FORMAT,
                    depth_write_enabled: Some(depth_write),
                    depth_compare: Some(wgpu::CompareFunction::LessEqual),
                    stencil: Default::default(),
                    bias: Default::default(),
                }),
                multisample: self.multisample,
                fragment: Some(wgpu::FragmentState {
                    module: shader,
                    entry_point: Some("fs_main"),
                    compilation_options: self.options.clone(),
                    targets: &[Some(wgpu::ColorTargetState {
                        format: self.format,
                        blend,
                        write_mask: wgpu::ColorWrites::ALL,
                    })],
                }),
                multiview_mask: None,
                cache: None,
            })
    }
}

impl SceneRenderer {
    pub fn new(gpu: &Gpu, statics: &SceneStatic) -> Self {
        let device = &gpu.device;
        let samples = gpu.sample_count();
        let (globals, layout, bind_group) = globals_binding(device);
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("scene"),
            bind_group_layouts: &[Some(&layout)],
            immediate_size: 0,
        });
        let mesh_shader = wgsl(device, "mesh.wgsl", include_str!("../../shaders/mesh.wgsl"));
        let line_shader = wgsl(
            device,
            "lines.wgsl",
            include_str!("../../shaders/lines.wgsl"),
        );
        // The downlevel path: the shaders encode sRGB (their `srgb_encode` override).
        let constants: &[(&str, f64)] = &[(
            "srgb_encode",
            if gpu.encodes_srgb_in_shader() {
                1.0
            } else {
                0.0
            },
        )];
        let pipelines = Pipelines {
            device,
            layout: &pipeline_layout,
            format: gpu.color_format(),
            multisample: wgpu::MultisampleState {
                count: samples,
                ..Default::default()
            },
            options: wgpu::PipelineCompilationOptions {
                constants,
                ..Default::default()
            },
        };
        let mesh_pipeline_opaque = pipelines.mesh(&mesh_shader, false);
        let mesh_pipeline_blend = pipelines.mesh(&mesh_shader, true);
        let line_pipeline = pipelines.lines(&line_shader);
        let (instances, instance_capacity) = Self::buffer(device, "instances", 256, 128);
        let (lines, line_capacity) = Self::buffer(device, "lines", 1024, 28);
        Self {
            samples,
            mesh_pipeline_opaque,
            mesh_pipeline_blend,
            line_pipeline,
            globals,
            bind_group,
            scan: upload(device, "scan", &GpuMesh::from_trimesh(&statics.scan)),
            rings: statics
                .rings
                .iter()
                .map(|r| upload(device, "ring", &GpuMesh::from_trimesh(r)))
                .collect(),
            cylinder: upload(device, "cylinder", &cylinder(24)),
            cone: upload(device, "cone", &cone(24)),
            sphere: upload(device, "sphere", &sphere(12, 24)),
            instances,
            instance_capacity,
            lines,
            line_capacity,
        }
    }

    /// A vertex buffer for `count` items of `stride` bytes.
    fn buffer(device: &wgpu::Device, label: &str, count: u64, stride: u64) -> (wgpu::Buffer, u64) {
        let buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(label),
            size: count * stride,
            usage: wgpu::BufferUsages::VERTEX | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        (buffer, count)
    }

    /// The MSAA sample count targets for this renderer must have.
    pub fn samples(&self) -> u32 {
        self.samples
    }

    /// Replace the patient's meshes (a new scan or new rings).
    pub fn set_statics(&mut self, gpu: &Gpu, statics: &SceneStatic) {
        self.scan = upload(&gpu.device, "scan", &GpuMesh::from_trimesh(&statics.scan));
        self.rings = statics
            .rings
            .iter()
            .map(|r| upload(&gpu.device, "ring", &GpuMesh::from_trimesh(r)))
            .collect();
    }

    fn mesh(&self, id: MeshId) -> Option<&UploadedMesh> {
        match id {
            MeshId::Scan => Some(&self.scan),
            MeshId::Ring(k) => self.rings.get(k),
            MeshId::Cylinder => Some(&self.cylinder),
            MeshId::Cone => Some(&self.cone),
            MeshId::Sphere => Some(&self.sphere),
        }
    }

    /// Draw `list` seen by `camera` into `target` (submitted; not waited for).
    pub fn render(
        &mut self,
        gpu: &Gpu,
        target: &RenderTarget,
        list: &DrawList,
        camera: &OrbitCamera,
    ) {
        let device = &gpu.device;
        let aspect = target.width as f32 / target.height as f32;
        let eye = camera.eye();
        let (right, up) = camera.basis();
        // Key light above the viewer's left shoulder.
        let key = (camera.back() + 0.8 * up - 0.5 * right).normalize();
        let globals = Globals {
            view_proj: camera.view_projection(aspect).to_cols_array_2d(),
            eye: eye.extend(1.0).to_array(),
            key_light: key.extend(0.0).to_array(),
        };
        gpu.queue
            .write_buffer(&self.globals, 0, bytemuck::bytes_of(&globals));
        if list.instances.len() as u64 > self.instance_capacity {
            let n = (list.instances.len() as u64).next_power_of_two();
            (self.instances, self.instance_capacity) = Self::buffer(
                device,
                "instances",
                n,
                std::mem::size_of::<Instance>() as u64,
            );
        }
        if list.lines.len() as u64 > self.line_capacity {
            let n = (list.lines.len() as u64).next_power_of_two();
            (self.lines, self.line_capacity) =
                Self::buffer(device, "lines", n, std::mem::size_of::<LineVertex>() as u64);
        }
        if !list.instances.is_empty() {
            gpu.queue
                .write_buffer(&self.instances, 0, bytemuck::cast_slice(&list.instances));
        }
        if !list.lines.is_empty() {
            gpu.queue
                .write_buffer(&self.lines, 0, bytemuck::cast_slice(&list.lines));
        }
        let mut encoder = device.create_command_encoder(&Default::default());
        {
            let [mut r, mut g, mut b, a] = palette::BACKGROUND;
            if gpu.encodes_srgb_in_shader() {
                // A plain target stores what it is given: the clear colour encoded, as the
                // shaders encode theirs.
                [r, g, b] = [r, g, b].map(linear_to_srgb);
            }
            let (view, resolve) = match &target.msaa {
                Some(msaa) => (msaa, Some(&target.color_view)),
                None => (&target.color_view, None),
            };
            let mut pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("scene"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view,
                    depth_slice: None,
                    resolve_target: resolve,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Clear(wgpu::Color { r, g, b, a }),
                        store: wgpu::StoreOp::Store,
                    },
                })],
                depth_stencil_attachment: Some(wgpu::RenderPassDepthStencilAttachment {
                    view: &target.depth,
                    depth_ops: Some(wgpu::Operations {
                        load: wgpu::LoadOp::Clear(1.0),
                        store: wgpu::StoreOp::Discard,
                    }),
                    stencil_ops: None,
                }),
                ..Default::default()
            });
            pass.set_bind_group(0, &self.bind_group, &[]);
            pass.set_vertex_buffer(1, self.instances.slice(..));
            // Opaque meshes, then lines, then blended meshes over both.
            for transparent in [false, true] {
                if transparent && !list.lines.is_empty() {
                    pass.set_pipeline(&self.line_pipeline);
                    pass.set_vertex_buffer(0, self.lines.slice(..));
                    pass.draw(0..list.lines.len() as u32, 0..1);
                    pass.set_vertex_buffer(1, self.instances.slice(..));
                }
                pass.set_pipeline(if transparent {
                    &self.mesh_pipeline_blend
                } else {
                    &self.mesh_pipeline_opaque
                });
                for batch in list.batches.iter().filter(|b| b.transparent == transparent) {
                    let Some(mesh) = self.mesh(batch.mesh) else {
                        continue;
                    };
                    pass.set_vertex_buffer(0, mesh.vertices.slice(..));
                    pass.set_index_buffer(mesh.indices.slice(..), wgpu::IndexFormat::Uint32);
                    pass.draw_indexed(0..mesh.count, 0, batch.first..batch.first + batch.count);
                }
            }
        }
        gpu.queue.submit([encoder.finish()]);
    }
}

/// Offscreen rendering with readback: the recorder's and the tests' way to get pixels.
pub struct Offscreen {
    pub gpu: Gpu,
    pub renderer: SceneRenderer,
    pub target: RenderTarget,
    readback: wgpu::Buffer,
    padded_row: u32,
}

impl Offscreen {
    pub fn new(
        gpu: Gpu,
        statics: &SceneStatic,
        width: u32,
        height: u32,
    ) -> Result<Self, RenderError> {
        let renderer = SceneRenderer::new(&gpu, statics);
        let target = RenderTarget::new(&gpu, width, height, renderer.samples())?;
        gpu.check()?;
        let align = wgpu::COPY_BYTES_PER_ROW_ALIGNMENT;
        let padded_row = (4 * width).div_ceil(align) * align;
        let readback = gpu.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("readback"),
            size: padded_row as u64 * height as u64,
            usage: wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::MAP_READ,
            mapped_at_creation: false,
        });
        Ok(Self {
            gpu,
            renderer,
            target,
            readback,
            padded_row,
        })
    }

    /// Render and read the image back (blocks until the GPU is done).
    pub fn capture(
        &mut self,
        list: &DrawList,
        camera: &OrbitCamera,
    ) -> Result<RgbaImage, RenderError> {
        self.renderer.render(&self.gpu, &self.target, list, camera);
        let (w, h) = (self.target.width, self.target.height);
        let mut encoder = self.gpu.device.create_command_encoder(&Default::default());
        encoder.copy_texture_to_buffer(
            wgpu::TexelCopyTextureInfo {
                texture: &self.target.color,
                mip_level: 0,
                origin: wgpu::Origin3d::ZERO,
                aspect: wgpu::TextureAspect::All,
            },
            wgpu::TexelCopyBufferInfo {
                buffer: &self.readback,
                layout: wgpu::TexelCopyBufferLayout {
                    offset: 0,
                    bytes_per_row: Some(self.padded_row),
                    rows_per_image: Some(h),
                },
            },
            wgpu::Extent3d {
                width: w,
                height: h,
                depth_or_array_layers: 1,
            },
        );
        self.gpu.queue.submit([encoder.finish()]);
        let slice = self.readback.slice(..);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.gpu
            .device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| RenderError::Readback(e.to_string()))?;
        rx.recv()
            .map_err(|e| RenderError::Readback(e.to_string()))?
            .map_err(|e| RenderError::Readback(e.to_string()))?;
        let mut pixels = Vec::with_capacity((4 * w * h) as usize);
        {
            let data = slice
                .get_mapped_range()
                .map_err(|e| RenderError::Readback(e.to_string()))?;
            for row in data.chunks(self.padded_row as usize) {
                pixels.extend_from_slice(&row[..(4 * w) as usize]);
            }
        }
        self.readback.unmap();
        self.gpu.check()?;
        Ok(RgbaImage {
            width: w,
            height: h,
            pixels,
        })
    }
}

/// The sRGB transfer function (IEC 61966-2-1) of a linear value in [0, 1]: what the hardware
/// applies writing an sRGB target, and shaders/*.wgsl's `linear_to_srgb` on the downlevel path.
pub fn linear_to_srgb(c: f64) -> f64 {
    let c = c.clamp(0.0, 1.0);
    if c <= 0.0031308 {
        12.92 * c
    } else {
        1.055 * c.powf(1.0 / 2.4) - 0.055
    }
}
