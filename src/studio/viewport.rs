//! The 3D view of the studio: the project's renderer drawing into a texture on eframe's wgpu
//! device, shown as an image; orbit (left drag), pan (right or middle drag, or shift + left),
//! zoom (wheel), double-click to reset; click to pick a ring, limb or pad.

use crate::render::camera::{OrbitCamera, ViewPreset};
use crate::render::draw::{self, ArrowScale, Layers, v3};
use crate::render::gpu::{Gpu, RenderTarget, SceneRenderer};
use crate::scene::{Scene, SceneFrame};
use glam::Vec3;

/// What a click picked.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Picked {
    Ring(usize),
    /// SGP k (0-based), limb i (0-based).
    Limb(usize, usize),
    /// Ring k+1's pad i (k 0-based over T11, T7, T4).
    Pad(usize, usize),
}

/// The central 3D view's own state: what it draws, from where, and what a click picked.
pub struct View3d {
    pub layers: Layers,
    pub camera: OrbitCamera,
    /// Where a double-click takes the camera back to (the scene's framing).
    pub home: OrbitCamera,
    /// eframe's wgpu device, where the window has one (none in the tests' harness).
    pub wgpu: Option<egui_wgpu::RenderState>,
    pub gpu: Option<GpuView>,
    /// The scene's ring meshes for picking, made once a scene arrives.
    pub pick_meshes: Vec<parry3d::shape::TriMesh>,
    pub picked: Option<Picked>,
}

impl Default for View3d {
    fn default() -> Self {
        let camera = OrbitCamera::framing(Vec3::splat(-0.2), Vec3::splat(0.2), ViewPreset::Oblique);
        Self {
            layers: Layers::default(),
            camera,
            home: camera,
            wgpu: None,
            gpu: None,
            pick_meshes: Vec::new(),
            picked: None,
        }
    }
}

pub struct GpuView {
    gpu: Gpu,
    renderer: SceneRenderer,
    target: Option<RenderTarget>,
    texture: Option<egui::TextureId>,
    egui_renderer: std::sync::Arc<egui::mutex::RwLock<egui_wgpu::Renderer>>,
    /// What the texture shows now: a frame is drawn again only when this changes.
    drawn: Option<DrawKey>,
}

/// Everything a drawn frame depends on.
#[derive(Clone, Copy, Debug, PartialEq)]
struct DrawKey {
    generation: u64,
    t: f64,
    layers: Layers,
    camera: OrbitCamera,
    size: [u32; 2],
}

impl GpuView {
    pub fn new(rs: &egui_wgpu::RenderState, scene: &Scene) -> Self {
        let gpu = Gpu {
            adapter: rs.adapter.clone(),
            device: rs.device.clone(),
            queue: rs.queue.clone(),
            info: rs.adapter.get_info(),
            errors: None,
        };
        let renderer = SceneRenderer::new(&gpu, &scene.statics);
        Self {
            gpu,
            renderer,
            target: None,
            texture: None,
            egui_renderer: rs.renderer.clone(),
            drawn: None,
        }
    }

    pub fn describe(&self) -> String {
        format!("{}, MSAA x{}", self.gpu.describe(), self.renderer.samples())
    }

    pub fn set_scene(&mut self, scene: &Scene) {
        self.renderer.set_statics(&self.gpu, &scene.statics);
        self.drawn = None;
    }

    /// Draw `frame` (of the run `generation`) at `size` pixels; returns the texture to show.
    /// Nothing is drawn when nothing it depends on changed since the last call.
    pub fn draw(
        &mut self,
        generation: u64,
        scene: &Scene,
        frame: &SceneFrame,
        layers: &Layers,
        camera: &OrbitCamera,
        size: [u32; 2],
    ) -> Option<egui::TextureId> {
        let [w, h] = [size[0].max(1), size[1].max(1)];
        let key = DrawKey {
            generation,
            t: frame.t,
            layers: *layers,
            camera: *camera,
            size: [w, h],
        };
        if self.drawn == Some(key) && self.texture.is_some() {
            return self.texture;
        }
        let resized = self
            .target
            .as_ref()
            .is_none_or(|t| t.width != w || t.height != h);
        if resized {
            let target = RenderTarget::new(&self.gpu, w, h, self.renderer.samples()).ok()?;
            let mut r = self.egui_renderer.write();
            let id = match self.texture {
                Some(id) => {
                    r.update_egui_texture_from_wgpu_texture(
                        &self.gpu.device,
                        &target.display_view,
                        wgpu::FilterMode::Linear,
                        id,
                    );
                    id
                }
                None => r.register_native_texture(
                    &self.gpu.device,
                    &target.display_view,
                    wgpu::FilterMode::Linear,
                ),
            };
            self.texture = Some(id);
            self.target = Some(target);
        }
        let list = draw::build(&scene.statics, frame, layers, &ArrowScale::default());
        let target = self.target.as_ref()?;
        self.renderer.render(&self.gpu, target, &list, camera);
        self.drawn = Some(key);
        self.texture
    }
}

/// Camera input on the view's response. Returns a click position (in pixels of the view).
pub fn handle_input(
    ui: &egui::Ui,
    response: &egui::Response,
    camera: &mut OrbitCamera,
    home: &OrbitCamera,
) -> Option<egui::Vec2> {
    let d = response.drag_delta();
    let size = response.rect.size();
    let shift = ui.input(|i| i.modifiers.shift);
    if response.dragged_by(egui::PointerButton::Primary) && !shift {
        camera.orbit(-d.x * 0.01, d.y * 0.01);
    } else if response.dragged_by(egui::PointerButton::Secondary)
        || response.dragged_by(egui::PointerButton::Middle)
        || (response.dragged_by(egui::PointerButton::Primary) && shift)
    {
        camera.pan(d.x / size.y.max(1.0), d.y / size.y.max(1.0));
    }
    if response.hovered() {
        let scroll = ui.input(|i| i.smooth_scroll_delta.y);
        if scroll != 0.0 {
            camera.zoom((scroll * 0.002).exp());
        }
    }
    if response.double_clicked() {
        *camera = *home;
        return None;
    }
    if response.clicked() {
        return response
            .interact_pointer_pos()
            .map(|p| p - response.rect.min);
    }
    None
}

/// The camera's home: the scan framed from a preset.
pub fn home(scene: &Scene, preset: ViewPreset) -> OrbitCamera {
    let (lo, hi) = draw::scan_bounds(&scene.statics);
    OrbitCamera::framing(lo, hi, preset)
}

/// Distance from the ray (o, d) to the segment a-b, and the ray parameter there.
fn ray_segment(o: Vec3, d: Vec3, a: Vec3, b: Vec3) -> (f32, f32) {
    let ab = b - a;
    let mut best = (f32::INFINITY, 0.0);
    for k in 0..=32 {
        let p = a + ab * (k as f32 / 32.0);
        let t = (p - o).dot(d).max(0.0);
        let dist = (o + d * t - p).length();
        if dist < best.0 {
            best = (dist, t);
        }
    }
    best
}

/// The ring solids as parry3d meshes (in their own frames), for picking.
pub fn pick_meshes(scene: &Scene) -> Vec<parry3d::shape::TriMesh> {
    scene
        .statics
        .rings
        .iter()
        .filter_map(|m| crate::patient::rings::parry_mesh(m).ok())
        .collect()
}

/// The nearest limb, pad or ring under a pixel: limbs and pads within their drawn radius, rings
/// by a ray cast against their solids.
pub fn pick(
    rings: &[parry3d::shape::TriMesh],
    frame: &SceneFrame,
    camera: &OrbitCamera,
    px: egui::Vec2,
    size: egui::Vec2,
) -> Option<Picked> {
    let (w, h) = (size.x.max(1.0) as u32, size.y.max(1.0) as u32);
    let (o, d) = camera.ray(px.x, px.y, w, h);
    let mut best: Option<(f32, Picked)> = None;
    let mut offer = |t: f32, p: Picked| {
        if best.is_none_or(|b| t < b.0) {
            best = Some((t, p));
        }
    };
    for (k, sgp) in frame.limbs.iter().enumerate() {
        for (i, limb) in sgp.iter().enumerate() {
            let (dist, t) = ray_segment(o, d, v3(&limb.base), v3(&limb.platform));
            if dist < 0.008 {
                offer(t, Picked::Limb(k, i));
            }
        }
    }
    for (k, pads) in frame.pads.iter().enumerate() {
        for (i, pad) in pads.iter().enumerate() {
            let p = v3(&pad.position);
            let t = (p - o).dot(d).max(0.0);
            if (o + d * t - p).length() < 0.016 {
                offer(t, Picked::Pad(k, i));
            }
        }
    }
    for (k, pose) in frame.rings.iter().enumerate() {
        let Some(mesh) = rings.get(k) else { continue };
        let inv = draw::pose_matrix(pose).inverse();
        let ray = parry3d::query::Ray::new(inv.transform_point3(o), inv.transform_vector3(d));
        if let Some(t) = parry3d::query::RayCast::cast_local_ray(mesh, &ray, 100.0, false) {
            offer(t, Picked::Ring(k));
        }
    }
    best.map(|b| b.1)
}
