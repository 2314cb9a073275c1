//! Text labels on headless renders, painted with egui into the offscreen target
//! (`egui_wgpu::Renderer` in a second render pass).

use crate::render::{Gpu, OFFSCREEN_FORMAT};
use egui::{Align2, Color32, FontId, Pos2, Rect, Vec2};

/// Where a label goes.
#[derive(Debug, Clone)]
pub struct Label {
    pub text: String,
    pub anchor: Align2,
    /// A colour square drawn before the text (legend entries).
    pub swatch: Option<[u8; 3]>,
}

impl Label {
    /// A label in the top-left corner.
    pub fn top_left(text: &str) -> Self {
        Self {
            text: text.to_string(),
            anchor: Align2::LEFT_TOP,
            swatch: None,
        }
    }
    /// A label in the bottom-left corner.
    pub fn bottom_left(text: &str) -> Self {
        Self {
            text: text.to_string(),
            anchor: Align2::LEFT_BOTTOM,
            swatch: None,
        }
    }
    /// A legend entry in the top-right corner: a square of `color` (sRGB) and `text`;
    /// successive entries stack downwards.
    pub fn legend(color: [u8; 3], text: &str) -> Self {
        Self {
            text: text.to_string(),
            anchor: Align2::RIGHT_TOP,
            swatch: Some(color),
        }
    }
}

/// egui context and renderer for labels.
pub struct LabelPainter {
    ctx: egui::Context,
    renderer: egui_wgpu::Renderer,
}

impl std::fmt::Debug for LabelPainter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("LabelPainter")
    }
}

impl LabelPainter {
    /// A painter for the offscreen format.
    pub fn new(device: &wgpu::Device) -> Self {
        Self {
            ctx: egui::Context::default(),
            renderer: egui_wgpu::Renderer::new(
                device,
                OFFSCREEN_FORMAT,
                egui_wgpu::RendererOptions {
                    dithering: false,
                    ..Default::default()
                },
            ),
        }
    }

    /// Paint `labels` over `view` (already rendered) of `size` pixels.
    pub fn paint(
        &mut self,
        gpu: &Gpu,
        encoder: &mut wgpu::CommandEncoder,
        view: &wgpu::TextureView,
        size: [u32; 2],
        labels: &[Label],
        dark: bool,
    ) {
        let screen = Rect::from_min_size(Pos2::ZERO, Vec2::new(size[0] as f32, size[1] as f32));
        let input = egui::RawInput {
            screen_rect: Some(screen),
            ..Default::default()
        };
        let font = FontId::proportional((size[1] as f32 / 30.0).clamp(11.0, 28.0));
        let (fg, bg) = if dark {
            (
                Color32::from_rgb(235, 235, 235),
                Color32::from_black_alpha(150),
            )
        } else {
            (
                Color32::from_rgb(20, 20, 20),
                Color32::from_white_alpha(170),
            )
        };
        let mut out = self.ctx.run_ui(input, |ui| {
            let painter = ui.painter();
            let pad = 6.0;
            // height used by stacked top-right entries; a narrow tile starts them below the
            // title row so that the two do not overlap
            let mut right_top = if size[0] < 720 {
                painter
                    .layout_no_wrap("Ag".into(), font.clone(), fg)
                    .size()
                    .y
                    + 10.0
            } else {
                0.0
            };
            for l in labels {
                let mut pos = match l.anchor {
                    Align2::LEFT_BOTTOM => Pos2::new(pad, screen.height() - pad),
                    Align2::RIGHT_TOP => Pos2::new(screen.width() - pad, pad),
                    Align2::RIGHT_BOTTOM => Pos2::new(screen.width() - pad, screen.height() - pad),
                    _ => Pos2::new(pad, pad),
                };
                if l.anchor == Align2::RIGHT_TOP {
                    pos.y += right_top;
                }
                let galley = painter.layout_no_wrap(l.text.clone(), font.clone(), fg);
                let h = galley.size().y;
                let sw = if l.swatch.is_some() { h + 4.0 } else { 0.0 };
                let size = galley.size() + Vec2::new(sw, 0.0);
                let rect = l.anchor.anchor_size(pos, size);
                painter.rect_filled(rect.expand(3.0), 3.0, bg);
                if let Some(c) = l.swatch {
                    let sq = Rect::from_min_size(
                        rect.min + Vec2::new(0.0, h * 0.15),
                        Vec2::splat(h * 0.7),
                    );
                    painter.rect_filled(sq, 1.0, Color32::from_rgb(c[0], c[1], c[2]));
                }
                painter.galley(rect.min + Vec2::new(sw, 0.0), galley, fg);
                if l.anchor == Align2::RIGHT_TOP {
                    right_top += h + 8.0;
                }
            }
        });
        let ppp = out.pixels_per_point;
        let prims = self.ctx.tessellate(out.shapes, ppp);
        for (id, deltas) in &out.textures_delta.set {
            for delta in deltas {
                self.renderer
                    .update_texture(&gpu.device, &gpu.queue, *id, delta);
            }
        }
        let sd = egui_wgpu::ScreenDescriptor {
            size_in_pixels: size,
            pixels_per_point: ppp,
        };
        let extra = self
            .renderer
            .update_buffers(&gpu.device, &gpu.queue, encoder, &prims, &sd);
        if !extra.is_empty() {
            gpu.queue.submit(extra);
        }
        {
            let pass = encoder.begin_render_pass(&wgpu::RenderPassDescriptor {
                label: Some("labels"),
                color_attachments: &[Some(wgpu::RenderPassColorAttachment {
                    view,
                    depth_slice: None,
                    resolve_target: None,
                    ops: wgpu::Operations {
                        load: wgpu::LoadOp::Load,
                        store: wgpu::StoreOp::Store,
                    },
                })],
                depth_stencil_attachment: None,
                timestamp_writes: None,
                occlusion_query_set: None,
                multiview_mask: None,
            });
            let mut pass = pass.forget_lifetime();
            self.renderer.render(&mut pass, &prims, &sd);
        }
        for id in &out.textures_delta.free {
            self.renderer.free_texture(id);
        }
        // applied above: epaint's debug builds panic on dropping unapplied deltas
        out.textures_delta.clear();
    }
}
