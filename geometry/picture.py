"""Pictures onto cells: which cells a magnet turns dark (the cells are the display's pixels).

A picture is a darkness array (H, W) float in [0, 1] (1: black, what the magnet draws). It is
projected onto the cells along the magnet's view direction, fit to the drawable cells' extent, and
each cell takes the mean darkness over its footprint; a threshold, or an error diffusion over the
cells' neighbour graph for greyscale pictures, makes each cell on or off.

Directions are the way the magnet faces (from the magnet to the part): "down", "x+", "x-", "y+",
"y-". The view's picture axes (u right, v up, as the viewer standing behind the magnet sees it)
come from `view_axes`. Units: mm.
"""

import math

import numpy as np

#: Direction name -> (unit vector the magnet faces, u axis, v axis) in printer coordinates.
DIRECTIONS = {
    "down": ((0.0, 0.0, -1.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
    "y+": ((0.0, 1.0, 0.0), (1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "y-": ((0.0, -1.0, 0.0), (-1.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
    "x+": ((1.0, 0.0, 0.0), (0.0, -1.0, 0.0), (0.0, 0.0, 1.0)),
    "x-": ((-1.0, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 1.0)),
}
#: Test pictures that ship with the tool.
TEST_PICTURES = ("checkerboard", "letter", "gradient")
MAX_PIXELS = 16_000_000  # a picture larger than this is refused (a decompression bomb otherwise)
MAX_SIDE = 1024          # pictures are read at most this many pixels across
MAX_TEXT = 40            # characters of a text picture (one line)


class PictureError(ValueError):
    """A picture cannot be read or used."""


def view_axes(direction):
    """(d, u, v): the unit vector the magnet faces and the picture's right and up axes, (3,) each."""
    if direction not in DIRECTIONS:
        raise PictureError("the magnet's direction must be one of %s" % ", ".join(DIRECTIONS))
    return tuple(np.array(a, dtype=float) for a in DIRECTIONS[direction])


#: The formats a picture may have (Pillow's names); Pillow is asked to parse no other.
FORMATS = ("PNG", "JPEG", "GIF", "BMP", "WEBP")
MAX_BYTES = 20 << 20     # a picture file larger than this is refused before it is read


def open_regular(path, max_bytes=MAX_BYTES):
    """A binary file object of `path` if it is a regular file of at most `max_bytes`: never a
    link, a FIFO, a device or a folder (opened without following a link and without blocking, so
    a FIFO or a serial port cannot hold the reader). PictureError otherwise."""
    import os
    import stat

    flags = os.O_RDONLY | getattr(os, "O_NOFOLLOW", 0) | getattr(os, "O_NONBLOCK", 0)
    try:
        fd = os.open(path, flags)
    except FileNotFoundError:
        raise PictureError("the picture did not arrive (no such file)") from None
    except OSError:
        raise PictureError("the picture cannot be opened") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise PictureError("the picture is not a file")
        if info.st_size > max_bytes:
            raise PictureError("the picture is larger than %d MB" % (max_bytes >> 20))
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def load_image(path, max_pixels=MAX_PIXELS):
    """The darkness (H, W) float in [0, 1] of a PNG / JPEG / GIF / BMP / WebP file: 1 - luminance,
    transparent pixels white. PictureError for anything that is not a regular file, not a picture
    of those formats, or too large."""
    try:
        from PIL import Image
    except ImportError:  # pragma: no cover - a dependency
        raise PictureError("reading pictures needs Pillow (pip install Pillow)") from None
    with open_regular(path) as handle:
        try:
            with Image.open(handle, formats=FORMATS) as img:
                w, h = img.size
                if w < 1 or h < 1 or w * h > max_pixels:
                    raise PictureError("the picture is %d x %d pixels; at most %d pixels are read" % (w, h, max_pixels))
                img.draft("L", (min(w, 2048), min(h, 2048)))  # JPEGs decode smaller, quicker
                la = img.convert("LA")
                # a display has at most a few thousand cells: 1024 pixels across are plenty (and
                # keep a Pi's memory low)
                la.thumbnail((MAX_SIDE, MAX_SIDE))
                rgba = np.asarray(la, dtype=np.float32) / 255.0
        except PictureError:
            raise
        except Image.UnidentifiedImageError:
            raise PictureError("cannot read the picture: it is not a PNG, JPEG, GIF, BMP or WebP file") from None
        except Exception as exc:  # PIL raises many kinds for a file that is not a picture
            raise PictureError("cannot read the picture: %s" % (" ".join(str(exc).split()) or exc.__class__.__name__)) \
                from None
    luminance, alpha = rgba[..., 0], rgba[..., 1]
    return np.clip((1.0 - luminance) * alpha, 0.0, 1.0)


def builtin_picture(name, n=7, size=280):
    """A test picture's darkness (size, size): an n x n checkerboard (dark top left), the letter A,
    or a left-to-right gradient from white to black."""
    if name == "checkerboard":
        idx = (np.arange(size) * n // size)
        return ((idx[:, None] + idx[None, :]) % 2 == 0).astype(float)
    if name == "gradient":
        return np.tile(np.linspace(0.0, 1.0, size), (size, 1))
    if name == "letter":
        from shapely import geometry

        # a block "A": two legs and a bar, as polygons in a unit square (y up)
        shape = geometry.Polygon([(0.1, 0.0), (0.4, 1.0), (0.6, 1.0), (0.9, 0.0), (0.7, 0.0), (0.5, 0.68),
                                  (0.3, 0.0)]).union(geometry.box(0.28, 0.3, 0.72, 0.45))
        ys, xs = np.mgrid[0:size, 0:size]
        from shapely import contains_xy

        return contains_xy(shape, (xs + 0.5) / size, 1.0 - (ys + 0.5) / size).astype(float)
    raise PictureError("no test picture %r (there are %s)" % (name, ", ".join(TEST_PICTURES)))


def check_text(text):
    """`text` as one line (runs of white space one space), or PictureError: not a string, a control
    character, nothing left, more than MAX_TEXT characters."""
    if not isinstance(text, str):
        raise PictureError("the text must be a string")
    if any(not ch.isprintable() and not ch.isspace() for ch in text):
        raise PictureError("the text holds a control character")
    text = " ".join(text.split())
    if not text:
        raise PictureError("there is no text to draw")
    if len(text) > MAX_TEXT:
        raise PictureError("the text has %d characters; at most %d fit on a display" % (len(text), MAX_TEXT))
    return text


def text_picture(text, height=96):
    """The darkness (h, w) of `text` set in one line, black on white, in Pillow's own font (a
    scalable one from Pillow 10.1 on, else its small bitmap font scaled up); `check_text` first."""
    from PIL import Image, ImageDraw, ImageFont

    text = check_text(text)
    try:
        font = ImageFont.load_default(size=height)
    except TypeError:  # Pillow < 10.1
        font = ImageFont.load_default()
    try:
        left, top, right, bottom = ImageDraw.Draw(Image.new("L", (1, 1))).textbbox((0, 0), text, font=font)
        pad = max(2, (bottom - top) // 8)
        img = Image.new("L", (right - left + 2 * pad, bottom - top + 2 * pad), 255)
        ImageDraw.Draw(img).text((pad - left, pad - top), text, fill=0, font=font)
    except (UnicodeError, ValueError, OSError) as exc:  # a character the font cannot encode
        raise PictureError("cannot set the text: %s" % exc) from None
    if img.height < height:
        img = img.resize((max(1, round(img.width * height / img.height)), height), Image.NEAREST)
    return 1.0 - np.asarray(img, dtype=np.float32) / 255.0


def darkness_of(image=None, test_picture=None, text=None, n=7):
    """The darkness (h, w) of the one picture given: a file, a test picture's name (`n` squares for
    the checkerboard) or a text."""
    if sum(x is not None for x in (image, test_picture, text)) != 1:
        raise PictureError("give one picture: a file, a test picture or a text")
    if image is not None:
        return load_image(image)
    if text is not None:
        return text_picture(text)
    return builtin_picture(test_picture, n=n)


def facing(axes, direction, max_angle):
    """(n,) bool: the cells whose outward axis faces the magnet within `max_angle` degrees."""
    d = view_axes(direction)[0]
    axes = np.asarray(axes, dtype=float).reshape(-1, 3)
    norm = np.linalg.norm(axes, axis=1)
    cos = -(axes @ d) / np.where(norm > 0, norm, 1.0)
    return (norm > 0) & (cos >= math.cos(math.radians(max_angle)) - 1e-9)


def plane_coords(points, direction):
    """(n, 2) picture-plane coordinates (u, v) of (n, 3) points, mm."""
    _, u, v = view_axes(direction)
    p = np.asarray(points, dtype=float).reshape(-1, 3)
    return np.stack([p @ u, p @ v], axis=1)


def pitch(uv):
    """The median distance from each point to its nearest neighbour, mm (the cells' pitch)."""
    if len(uv) < 2:
        return 1.0
    from scipy.spatial import cKDTree

    d, _ = cKDTree(uv).query(uv, k=2)
    return float(np.median(d[:, 1])) or 1.0


def sample(darkness, uv, radius, scale=1.0, rotate=0.0, offset=(0.0, 0.0), box=None):
    """(n,) mean darkness of the picture over a disc of `radius` mm around each (u, v).

    The picture fits inside `box` ((u0, v0, u1, v1); default: the points' extent grown by
    `radius`), centred, its aspect kept; then scaled by `scale`, turned by `rotate` degrees
    (counter-clockwise) and moved by `offset` (mm) about the box centre. Outside it is white."""
    img = np.asarray(darkness, dtype=float)
    h, w = img.shape
    uv = np.asarray(uv, dtype=float).reshape(-1, 2)
    if box is None:
        lo, hi = uv.min(axis=0) - radius, uv.max(axis=0) + radius
    else:
        lo, hi = np.array(box[:2], dtype=float), np.array(box[2:], dtype=float)
    centre = (lo + hi) / 2.0 + np.asarray(offset, dtype=float)
    mm_per_px = max((hi[0] - lo[0]) / w, (hi[1] - lo[1]) / h) / max(scale, 1e-9)
    # sample points over a unit disc (the centre and two rings)
    rings = [(0.0, 0.0)] + [(0.45 * math.cos(a), 0.45 * math.sin(a)) for a in np.linspace(0, 2 * math.pi, 6, False)] \
        + [(0.85 * math.cos(a), 0.85 * math.sin(a)) for a in np.linspace(0, 2 * math.pi, 12, False) + 0.26]
    disc = np.array(rings) * radius
    pts = uv[:, None, :] + disc[None, :, :]                      # (n, k, 2)
    t = math.radians(rotate)
    rel = pts - centre
    rot = np.stack([math.cos(t) * rel[..., 0] + math.sin(t) * rel[..., 1],
                    -math.sin(t) * rel[..., 0] + math.cos(t) * rel[..., 1]], axis=-1)
    col = rot[..., 0] / mm_per_px + w / 2.0
    row = h / 2.0 - rot[..., 1] / mm_per_px
    inside = (col >= 0) & (col < w) & (row >= 0) & (row < h)
    values = np.zeros(col.shape)
    ci = np.clip(col.astype(int), 0, w - 1)
    ri = np.clip(row.astype(int), 0, h - 1)
    values[inside] = img[ri[inside], ci[inside]]
    return values.mean(axis=1)


def pixels(darkness, uv, threshold=0.5, dither=False):
    """(n,) bool: which cells turn dark. With `dither`, each cell's rounding error goes on to its
    neighbours not yet decided (the cells in reading order: top row first, left to right),
    weighted by closeness, so greyscale pictures keep their mean darkness."""
    value = np.asarray(darkness, dtype=float).copy()
    on = np.zeros(len(value), dtype=bool)
    if not dither or len(value) < 2:
        return value >= threshold
    from scipy.spatial import cKDTree

    uv = np.asarray(uv, dtype=float)
    step = pitch(uv)
    order = np.lexsort((uv[:, 0], -np.round(uv[:, 1] / (0.5 * step))))
    rank = np.empty(len(order), dtype=int)
    rank[order] = np.arange(len(order))
    tree = cKDTree(uv)
    for i in order:
        on[i] = value[i] >= threshold
        error = value[i] - (1.0 if on[i] else 0.0)
        near = [j for j in tree.query_ball_point(uv[i], 1.6 * step) if rank[j] > rank[i]]
        if near:
            weight = 1.0 / np.maximum(np.hypot(*(uv[near] - uv[i]).T), 1e-9)
            value[near] += error * weight / weight.sum()
    return on
