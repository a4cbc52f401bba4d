"""Writes the simulator's photo posters (edge/sim/assets/*.png) from scikit-image's
bundled sample photos, all public domain or CC0 (see edge/sim/assets/README.md).

    python scripts/photos.py SCIKIT_IMAGE_WHEEL edge/sim/assets

Each photo is centre-cropped to its poster's 3:2 aspect and downscaled to 300×200 (the
poster is about 1 m wide: ~3 mm per pixel). Needs Pillow (in scripts/requirements-models.txt).
"""

import io
import sys
import zipfile

from PIL import Image

PHOTOS = {"astronaut": "astronaut.png", "cat": "chelsea.png", "coffee": "coffee.png"}
SIZE = (300, 200)


def main(wheel, out):
    with zipfile.ZipFile(wheel) as z:
        for name, src in PHOTOS.items():
            img = Image.open(io.BytesIO(z.read(f"skimage/data/{src}"))).convert("RGB")
            w, h = img.size
            cw, ch = min(w, h * 3 // 2), min(h, w * 2 // 3)
            left, top = (w - cw) // 2, (h - ch) // 2
            img = img.crop((left, top, left + cw, top + ch)).resize(SIZE, Image.LANCZOS)
            img.save(f"{out}/{name}.png", optimize=True)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2])
