"""The cells' 3MF file: one closed object per cell, written plainly (no transforms, mm) and read
back fast. A file of exactly the shape `write_3mf` writes is read with regular expressions, any
other 3MF by expat, with the model's unpacked size bounded.
"""

import os
import re
import zipfile
from xml.parsers import expat
from xml.sax.saxutils import escape

import numpy as np

from .atomic import replacing
from .bundle import DesignError

_NS = "http://schemas.microsoft.com/3dmanufacturing/core/2015/02"
#: Largest cell model inside a .cells.3mf, uncompressed.
MAX_3MF_MODEL = 256 << 20


def write_3mf(path, named_meshes):
    """Write [(name, trimesh.Trimesh)] as one 3MF with one object each (mm, no transforms).

    The model's XML is what ElementTree writes for it, byte for byte (the shape `_parse_canonical`
    reads), but formatted an array at a time: an element per vertex cost the bunny's 286 cells
    0.8 s."""
    named_meshes = list(named_meshes)
    if named_meshes:
        parts = [_HEAD]
        for index, (name, mesh) in enumerate(named_meshes, start=1):
            verts = np.asarray(mesh.vertices, dtype=np.float64)
            faces = np.asarray(mesh.faces, dtype=np.int64)
            parts.append(('<object id="%d" name="%s" type="model"><mesh><vertices>'
                          % (index, escape(name, _ATTRIBUTE))).encode())
            parts.append((_VERTEX * len(verts) % tuple(verts.ravel().tolist())).encode())
            parts.append(b"</vertices><triangles>")
            parts.append((_TRIANGLE * len(faces) % tuple(faces.ravel().tolist())).encode())
            parts.append(b"</triangles></mesh></object>")
        parts.append(b"</resources><build>")
        parts.extend(b'<item objectid="%d" />' % index for index in range(1, len(named_meshes) + 1))
        parts.append(b"</build></model>")
    else:  # (ElementTree writes empty elements so)
        parts = [_HEAD[:-len(b"<resources>")], b"<resources /><build /></model>"]
    with replacing(path, binary=True) as handle, zipfile.ZipFile(handle, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("[Content_Types].xml",
                   '<?xml version="1.0" encoding="UTF-8"?>'
                   '<Types xmlns="http://schemas.openxmlformats.org/package/2006/content-types">'
                   '<Default Extension="rels" ContentType="application/vnd.openxmlformats-package.relationships+xml"/>'
                   '<Default Extension="model" ContentType="application/vnd.ms-package.3dmanufacturing-3dmodel+xml"/>'
                   '</Types>')
        z.writestr("_rels/.rels",
                   '<?xml version="1.0" encoding="UTF-8"?>'
                   '<Relationships xmlns="http://schemas.openxmlformats.org/package/2006/relationships">'
                   '<Relationship Target="/3D/3dmodel.model" Id="rel0" '
                   'Type="http://schemas.microsoft.com/3dmanufacturing/2013/01/3dmodel"/></Relationships>')
        z.writestr("3D/3dmodel.model", b"".join(parts))


_VERTEX = '<vertex x="%.5f" y="%.5f" z="%.5f" />'
_TRIANGLE = '<triangle v1="%d" v2="%d" v3="%d" />'
#: What ElementTree escapes in an attribute's value besides &, < and > (which `escape` does).
_ATTRIBUTE = {'"': "&quot;", "\r": "&#13;", "\n": "&#10;", "\t": "&#09;"}


def read_3mf(path, arrays=False):
    """{object name: trimesh.Trimesh} of a 3MF file, build-item transforms applied.

    With `arrays`, the values are (vertices, faces) pairs and trimesh is not needed.
    """
    what = os.path.basename(path)
    try:
        with zipfile.ZipFile(path) as z:
            model = next((n for n in z.namelist() if n.lower().endswith(".model")), None)
            if model is None:
                raise DesignError("%s holds no 3D model" % what)
            # the size a zip declares is not trusted: at most MAX_3MF_MODEL bytes are read
            with z.open(model) as handle:
                data = handle.read(MAX_3MF_MODEL + 1)
            if len(data) > MAX_3MF_MODEL:
                raise DesignError("%s unpacks to more than %d MB" % (what, MAX_3MF_MODEL >> 20))
            objects, items = _parse_model(data)
            del data
    except DesignError:
        raise
    except (OSError, zipfile.BadZipFile, expat.ExpatError, NotImplementedError, EOFError) as exc:
        raise DesignError("cannot read %s: %s" % (what, exc)) from None
    except (TypeError, ValueError) as exc:  # a missing or non-numeric attribute
        raise DesignError("cannot read %s: %s" % (what, str(exc)[:200])) from None
    try:
        result = {}
        for objectid, transform in items:
            entry = objects.get(objectid)
            if entry is None:
                continue
            name, verts, faces = entry
            if transform:
                t = np.array([float(v) for v in transform.split()]).reshape(4, 3)
                verts = verts @ t[:3] + t[3]
            if arrays:
                result[name] = (verts, faces)
            else:
                import trimesh

                result[name] = trimesh.Trimesh(verts, faces, process=False)
    except (TypeError, ValueError) as exc:  # a broken transform
        raise DesignError("cannot read %s: %s" % (what, str(exc)[:200])) from None
    return result


# write_3mf's own output, exactly (what ElementTree writes for it): a model of this shape is read
# with regular expressions and byte replacements, every other by expat. The patterns keep out
# entities, comments and anything else an XML parser would read differently.
_NUMBER = rb'-?[0-9]+(?:\.[0-9]+)?(?:[eE][-+]?[0-9]+)?'
_OBJECT = re.compile(
    rb'<object id="([0-9]+)" name="([-.\w]*)" type="model"><mesh><vertices>((?:<vertex x="%s" y="%s" z="%s" />)*)'
    rb'</vertices><triangles>((?:<triangle v1="[0-9]+" v2="[0-9]+" v3="[0-9]+" />)*)</triangles></mesh></object>'
    % (_NUMBER, _NUMBER, _NUMBER))
_HEAD = (b"<?xml version='1.0' encoding='utf-8'?>\n<model unit=\"millimeter\" xml:lang=\"en-US\" "
         b"xmlns=\"http://schemas.microsoft.com/3dmanufacturing/core/2015/02\"><resources>")
_TAIL = re.compile(rb'</resources><build>((?:<item objectid="[0-9]+" />)*)</build></model>')


def _parse_canonical(data):
    """`_parse_model` for a model exactly as `write_3mf` writes it (several times faster); None for
    any other."""
    if not data.startswith(_HEAD):
        return None
    end = data.rfind(b"</resources>")
    tail = _TAIL.fullmatch(data, max(end, 0))
    if tail is None:
        return None
    objects, at = {}, len(_HEAD)
    for match in _OBJECT.finditer(data, at, end):
        if match.start() != at:  # something else between two objects
            return None
        at = match.end()
        oid, name, verts, tris = (g.decode("ascii") if i < 2 else g for i, g in enumerate(match.groups()))
        v = _numbers(verts, (b'<vertex x="', b'" y="', b'" z="', b'" />'), np.float64)
        f = _numbers(tris, (b'<triangle v1="', b'" v2="', b'" v3="', b'" />'), np.int64)
        if not np.isfinite(v).all() or (len(f) and f.max() >= len(v)):
            raise ValueError("object %s has vertices that are not numbers or triangles without vertices" % oid[:20])
        if len(v) or len(f):
            objects[oid] = (name or "object-%s" % oid, v, f)
    if at != end:
        return None
    items = [(oid.decode("ascii"), None) for oid in re.findall(rb'objectid="([0-9]+)"', tail.group(1))]
    return objects, items


def _numbers(text, marks, dtype):
    """(n, 3) array of the numbers in the canonical elements `text`, whose markup is `marks`."""
    for mark in marks:
        text = text.replace(mark, b" ")
    values = np.fromstring(text.decode("ascii"), dtype=dtype, sep=" ")  # text mode: numbers checked above
    return values.reshape(-1, 3)


def _parse_model(data):
    """({object id: (name, vertices (n, 3) float, faces (m, 3) int)}, [(object id, transform)]) of a
    3MF model's XML, read as a stream by expat: no element is kept, only the numbers' text until
    their object is complete (a third of ElementTree's time on a bundle of many cells)."""
    fast = _parse_canonical(data)
    if fast is not None:
        return fast
    objects, items = {}, []
    verts, faces = [], []
    current = []   # [attributes of the object being read]
    tags = {}      # expat's "namespace tag" -> tag

    def attributes(attrs):  # expat's ordered list [name, value, ...] as a dict
        return dict(zip(attrs[0::2], attrs[1::2]))

    def close():  # objects do not nest: one ends where the next begins, or at the end
        if not current:
            return
        a = current.pop()
        v = np.array(verts, dtype=np.float64).reshape(-1, 3)
        f = np.array(faces, dtype=np.int64).reshape(-1, 3)
        del verts[:], faces[:]
        if not np.isfinite(v).all() or (len(f) and (f.min() < 0 or f.max() >= len(v))):
            raise ValueError("object %s has vertices that are not numbers or triangles without vertices"
                             % str(a.get("id"))[:20])
        if len(v) or len(f):
            objects[a.get("id")] = (a.get("name") or "object-%s" % a.get("id"), v, f)

    def start(name, attrs):
        tag = tags.get(name)
        if tag is None:
            tag = tags.setdefault(name, name[name.rfind(" ") + 1:])
        if tag == "vertex":
            if attrs[0::2] == ["x", "y", "z"]:  # as write_3mf and most writers order them
                verts.extend(attrs[1::2])
            else:
                a = attributes(attrs)
                verts.extend((a.get("x"), a.get("y"), a.get("z")))
        elif tag == "triangle":
            if attrs[0::2] == ["v1", "v2", "v3"]:
                faces.extend(attrs[1::2])
            else:
                a = attributes(attrs)
                faces.extend((a.get("v1"), a.get("v2"), a.get("v3")))
        elif tag == "object":
            close()
            current.append(attributes(attrs))
            del verts[:], faces[:]
        elif tag == "item":
            a = attributes(attrs)
            items.append((a.get("objectid"), a.get("transform")))

    parser = expat.ParserCreate(namespace_separator=" ")
    parser.ordered_attributes = True
    parser.StartElementHandler = start
    parser.Parse(data, True)
    close()
    return objects, items
