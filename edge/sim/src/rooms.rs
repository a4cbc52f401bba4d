//! How the room's walls, ceiling and floor look: the procedural surfaces every scene
//! has by default, bare paint with almost no texture, or real photos tiled over them.

use crate::photos::{PHOTOS, photo};
use crate::primitives::tex;
use crate::rng::Rng;
use crate::texture::{Pattern, Texture};

/// The look of the room's walls, ceiling and floor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RoomLook {
    /// Plaster and wallpaper with detail at every scale.
    Procedural,
    /// Freshly painted walls and ceiling, a smooth grey floor: faint mottling (±4 %
    /// brightness) with wavelengths of 0.6–1.3 m, nothing a flow patch of a few
    /// centimetres can lock onto.
    Bare,
    /// Real photos (the simulator's three) tiled over each wall and the ceiling, one
    /// per surface, each tile 0.9–1.5 m wide; the default floor.
    Photos,
}

/// Stream label of the looks' random draws: apart from the world's, so that the
/// default look's worlds stay as they were.
const STREAM: u64 = 7;
/// The floor's place among the faces.
const FLOOR: usize = 4;

/// Appends the textures of `look` for the faces `-x, +x, -y, +y, floor, ceiling` to
/// `textures` and returns their indices; `None` for the default look (the world keeps
/// its own).
pub(crate) fn dress(look: RoomLook, seed: u64, textures: &mut Vec<Texture>) -> Option<[usize; 6]> {
    let mut rng = Rng::stream(seed, STREAM);
    let mut faces = [0; 6];
    match look {
        RoomLook::Procedural => return None,
        RoomLook::Bare => {
            for (k, face) in faces.iter_mut().enumerate() {
                let grey = if k == FLOOR {
                    rng.range(0.35, 0.5)
                } else {
                    rng.range(0.7, 0.9)
                } as f32;
                let tint = [grey, grey * rng.range(0.95, 1.0) as f32, grey * 0.93];
                textures.push(Texture::bare(tint, &mut rng));
                *face = textures.len() - 1;
            }
        }
        RoomLook::Photos => {
            let first = (rng.next_u64() % PHOTOS.len() as u64) as usize;
            for (k, face) in faces.iter_mut().enumerate() {
                if k == FLOOR {
                    *face = tex::FLOOR;
                    continue;
                }
                let (name, _) = PHOTOS[(first + k) % PHOTOS.len()];
                let width_m = rng.range(0.9, 1.5);
                let size = [width_m, width_m * 2.0 / 3.0];
                // A damaged asset cannot ship (`photos`' test decodes each).
                textures.push(match photo(name) {
                    Some(p) => Texture::from_photo(&p.rgb, p.width, p.height, size, k == 1),
                    None => Texture::generate(Pattern::Picture, [0.5; 3], &mut rng),
                });
                *face = textures.len() - 1;
            }
        }
    }
    Some(faces)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn each_look_dresses_its_faces_and_the_default_none() {
        for (look, expect, made) in [
            (RoomLook::Procedural, None, 0),
            (RoomLook::Bare, Some([0, 1, 2, 3, 4, 5]), 6),
            (RoomLook::Photos, Some([0, 1, 2, 3, tex::FLOOR, 4]), 5),
        ] {
            let mut textures = Vec::new();
            assert_eq!(dress(look, 3, &mut textures), expect, "{look:?}");
            assert_eq!(textures.len(), made);
        }
    }
}
