"""Photos with their pose, as a drone writes them: JPEG + GPS EXIF, and a JSON sidecar.

A real exploration flight leaves JPEGs whose EXIF carries the GNSS position (GPSLatitude,
GPSLongitude, GPSAltitude) and the lens focal length; DJI-style drones add gimbal yaw / pitch.
Structure from motion (paper §3.2) needs only the position, to put the model into the mission
frame ("we incorporate GNSS coordinates of the UAV ... to the bundle adjustment"). We write both:

- ``NAME.jpg`` with EXIF GPS (WGS84, altitude above sea level) and FocalLength;
- ``NAME.json`` (sidecar) with the full pose: ``enu_m``, ``lat_deg``, ``lon_deg``, ``alt_m``,
  ``yaw_deg``, ``pitch_deg`` and ``camera`` (intrinsics, the mission's ``[camera]`` keys);
- on request, the drone's XMP packet with the gimbal angles (:func:`drone_xmp_bytes`, DJI's
  form; the simulated MAVLink camera on PX4 SITL, :mod:`gcs.sim.payload`, writes it).

Reading takes the position from EXIF GPS when present (what a real drone gives), else from the
sidecar's lat/lon/alt. The camera's attitude comes from the sidecar, else from the gimbal
angles the drone wrote into the photo's XMP (:func:`read_drone_xmp`: DJI's ``drone-dji`` and
Parrot's ``drone-parrot`` namespaces, which share one convention: pitch -90 is nadir, yaw in
degrees clockwise from true north), else is unknown (None). The lens and frame the photo
was taken with (:func:`read_exif_camera`: EXIF FocalLength, PixelX/YDimension, Make, Model) are
held against the mission's ``[camera]`` by :func:`check_camera`. An image with no position is
an :class:`InputError`. Rendered label images (for
``gcs proxy --labels-from-render``) live in ``IMAGES_DIR/labels/NAME.png``.
"""

from __future__ import annotations

import io
import json
import logging
import math
import re
from dataclasses import dataclass
from fractions import Fraction
from pathlib import Path
from xml.etree import ElementTree

import numpy as np
import piexif
from PIL import Image

from ..camera import CameraIntrinsics
from ..errors import InputError
from ..geodesy import LocalFrame
from ..io_util import write_bytes, write_json

log = logging.getLogger(__name__)

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".JPG", ".JPEG")
LABELS_DIR = "labels"
_JPEG_QUALITY = 93


@dataclass(frozen=True)
class ImagePose:
    """Where a photo was taken. ``yaw_deg`` / ``pitch_deg`` / ``camera`` None when unknown."""

    name: str                      # file name inside the image folder, e.g. "img_0003.jpg"
    position_enu: np.ndarray       # (3,) metres in the mission frame
    lat_deg: float
    lon_deg: float
    alt_m: float
    yaw_deg: float | None = None
    pitch_deg: float | None = None
    camera: CameraIntrinsics | None = None
    attitude_from: str | None = None   # "sidecar", "xmp" (the drone's gimbal angles) or None


# ---------------------------------------------------------------------------------------------
# EXIF helpers


def _rational(x: float, denominator: int = 10000) -> tuple[int, int]:
    f = Fraction(x).limit_denominator(denominator)
    return (f.numerator, f.denominator)


def _dms(deg: float) -> tuple[tuple[int, int], tuple[int, int], tuple[int, int]]:
    a = abs(deg)
    d = int(a)
    m = int((a - d) * 60)
    s = (a - d - m / 60.0) * 3600.0
    return ((d, 1), (m, 1), (round(s * 10000), 10000))


def _from_dms(dms, ref: bytes | str) -> float:
    d, m, s = (num / den for num, den in dms)
    v = d + m / 60.0 + s / 3600.0
    ref = ref.decode() if isinstance(ref, bytes) else ref
    return -v if ref in ("S", "W") else v


def gps_exif_bytes(lat_deg: float, lon_deg: float, alt_m: float,
                   camera: CameraIntrinsics | None = None) -> bytes:
    """EXIF block with GPS position (and focal length when ``camera`` is given)."""
    gps = {
        piexif.GPSIFD.GPSVersionID: (2, 3, 0, 0),
        piexif.GPSIFD.GPSLatitudeRef: b"N" if lat_deg >= 0 else b"S",
        piexif.GPSIFD.GPSLatitude: _dms(lat_deg),
        piexif.GPSIFD.GPSLongitudeRef: b"E" if lon_deg >= 0 else b"W",
        piexif.GPSIFD.GPSLongitude: _dms(lon_deg),
        piexif.GPSIFD.GPSAltitudeRef: 0 if alt_m >= 0 else 1,
        piexif.GPSIFD.GPSAltitude: _rational(abs(alt_m), 1000),
    }
    zeroth = {piexif.ImageIFD.Make: b"semantic-uav-planner",
              piexif.ImageIFD.Model: b"synthetic camera"}
    exif = {}
    if camera is not None:
        exif = {piexif.ExifIFD.FocalLength: _rational(camera.focal_length_mm, 1000),
                piexif.ExifIFD.FocalLengthIn35mmFilm:
                    round(camera.focal_length_mm * 36.0 / camera.sensor_width_mm),
                piexif.ExifIFD.PixelXDimension: camera.image_width_px,
                piexif.ExifIFD.PixelYDimension: camera.image_height_px}
    return piexif.dump({"0th": zeroth, "Exif": exif, "GPS": gps, "1st": {}, "thumbnail": None})


def read_gps_exif(path: str | Path) -> tuple[float, float, float] | None:
    """(lat_deg, lon_deg, alt_m) from a JPEG's EXIF, None when it carries no GPS position."""
    try:
        exif = piexif.load(str(path))
    except Exception:   # piexif raises ValueError / struct.error / InvalidImageDataError
        return None
    gps = exif.get("GPS") or {}
    need = (piexif.GPSIFD.GPSLatitude, piexif.GPSIFD.GPSLatitudeRef,
            piexif.GPSIFD.GPSLongitude, piexif.GPSIFD.GPSLongitudeRef)
    if not all(k in gps for k in need):
        return None
    try:
        lat = _from_dms(gps[piexif.GPSIFD.GPSLatitude], gps[piexif.GPSIFD.GPSLatitudeRef])
        lon = _from_dms(gps[piexif.GPSIFD.GPSLongitude], gps[piexif.GPSIFD.GPSLongitudeRef])
        alt = 0.0
        if piexif.GPSIFD.GPSAltitude in gps:
            num, den = gps[piexif.GPSIFD.GPSAltitude]
            alt = num / den * (-1.0 if gps.get(piexif.GPSIFD.GPSAltitudeRef, 0) == 1 else 1.0)
    except (ZeroDivisionError, TypeError, ValueError):
        return None
    if not (np.isfinite([lat, lon, alt]).all() and -90 <= lat <= 90 and -180 <= lon <= 180):
        return None
    return lat, lon, alt


@dataclass(frozen=True)
class DroneXmp:
    """The attitude and altitudes a drone writes into a photo's XMP (degrees, metres; None
    where the photo does not say). ``gimbal_*``: the camera's attitude in the world (DJI and
    Parrot write the gimbal's absolute angles: pitch -90 looks straight down, yaw clockwise
    from true north); ``flight_yaw_deg``: the airframe's heading; ``relative_alt_m``: above
    the take-off point; ``absolute_alt_m``: the drone's own altitude reference."""

    vendor: str
    gimbal_pitch_deg: float | None = None
    gimbal_yaw_deg: float | None = None
    gimbal_roll_deg: float | None = None
    flight_yaw_deg: float | None = None
    relative_alt_m: float | None = None
    absolute_alt_m: float | None = None


# XMP namespaces of the makers whose photos we read, and their property names (the same
# convention for both; see DroneXmp). Other makers' photos give position from EXIF and no
# attitude: structure from motion then finds the orientation without the gimbal's prior.
_XMP_VENDORS = {
    "http://www.dji.com/drone-dji/1.0/": ("DJI", {
        "gimbal_pitch_deg": "GimbalPitchDegree", "gimbal_yaw_deg": "GimbalYawDegree",
        "gimbal_roll_deg": "GimbalRollDegree", "flight_yaw_deg": "FlightYawDegree",
        "relative_alt_m": "RelativeAltitude", "absolute_alt_m": "AbsoluteAltitude"}),
    "http://www.parrot.com/drone-parrot/1.0/": ("Parrot", {
        "gimbal_pitch_deg": "CameraPitchDegree", "gimbal_yaw_deg": "CameraYawDegree",
        "gimbal_roll_deg": "CameraRollDegree", "flight_yaw_deg": "FlightYawDegree",
        "relative_alt_m": "RelativeAltitude", "absolute_alt_m": "AbsoluteAltitude"}),
}
_XMP_PACKET = re.compile(rb"<x:xmpmeta[^>]*>.*?</x:xmpmeta>", re.S)
# An XMP packet sits in the first APP1 segments, well inside the first megabyte of a JPEG.
_XMP_SCAN_BYTES = 1 << 20


def read_drone_xmp(path: str | Path) -> DroneXmp | None:
    """The gimbal attitude and altitudes in a photo's XMP packet (:class:`DroneXmp`), None
    when the photo has no packet of a maker we read. The packet is XML (RDF): each value may
    be an attribute of an ``rdf:Description`` or a child element; both are read. A value
    that is not a finite number is left out (None), as is a packet that is not well-formed."""
    try:
        with open(path, "rb") as f:
            head = f.read(_XMP_SCAN_BYTES)
    except OSError:
        return None
    m = _XMP_PACKET.search(head)
    if m is None:
        return None
    try:
        root = ElementTree.fromstring(m.group(0))
    except ElementTree.ParseError:     # (expat >= 2.4 refuses entity-expansion bombs too)
        log.warning("%s: XMP packet is not well-formed XML; its gimbal angles are ignored", path)
        return None
    values: dict[str, str] = {}            # "{namespace}Name" -> text, attributes and elements
    for el in root.iter():
        values.update(el.attrib)
        if el.text and el.text.strip() and not len(el):
            values[el.tag] = el.text.strip()
    for ns, (vendor, names) in _XMP_VENDORS.items():
        if not any(k.startswith("{" + ns + "}") for k in values):
            continue
        got = {}
        for field_name, prop in names.items():
            raw = values.get("{" + ns + "}" + prop)
            try:
                v = float(raw) if raw is not None else None
            except ValueError:
                v = None
            got[field_name] = v if v is not None and math.isfinite(v) else None
        return DroneXmp(vendor, **got)
    return None


_XMP_RDF = "http://www.w3.org/1999/02/22-rdf-syntax-ns#"


def drone_xmp_bytes(xmp: DroneXmp) -> bytes:
    """The XMP packet a drone of ``xmp.vendor`` ("DJI" or "Parrot") writes into its photos:
    one ``rdf:Description`` whose attributes are the known values, signed with two decimals
    as DJI writes them (``drone-dji:GimbalPitchDegree="-30.00"``); :func:`read_drone_xmp`
    reads it back."""
    found = [(ns, names) for ns, (vendor, names) in _XMP_VENDORS.items() if vendor == xmp.vendor]
    if not found:
        raise ValueError(f"XMP vendor {xmp.vendor!r}; allowed: "
                         f"{', '.join(v for v, _ in _XMP_VENDORS.values())}")
    ns, names = found[0]
    prefix = ns.rstrip("/").rsplit("/", 2)[-2]             # "drone-dji", "drone-parrot"
    attrs = "".join(f' {prefix}:{prop}="{getattr(xmp, name):+.2f}"'
                    for name, prop in names.items() if getattr(xmp, name) is not None)
    return (f'<x:xmpmeta xmlns:x="adobe:ns:meta/"><rdf:RDF xmlns:rdf="{_XMP_RDF}">'
            f'<rdf:Description rdf:about="" xmlns:{prefix}="{ns}"{attrs}/>'
            "</rdf:RDF></x:xmpmeta>").encode()


@dataclass(frozen=True)
class ExifCamera:
    """What a photo's EXIF says about the camera that took it (None where it is silent)."""

    make: str | None
    model: str | None
    focal_length_mm: float | None
    width_px: int | None
    height_px: int | None

    def describe(self, size: bool = True) -> str:
        """"DJI FC300S, 3.61 mm, 4000 x 2250 px" (what is known; the EXIF frame size only
        with ``size``)."""
        parts = [" ".join(p for p in (self.make, self.model) if p) or "camera"]
        if self.focal_length_mm is not None:
            parts.append(f"{self.focal_length_mm:g} mm")
        if size and self.width_px and self.height_px:
            parts.append(f"{self.width_px} x {self.height_px} px")
        return ", ".join(parts)


def _exif_text(v) -> str | None:
    if isinstance(v, bytes):
        v = v.split(b"\x00")[0].decode("ascii", errors="replace")
    if not isinstance(v, str):
        return None
    return v.strip() or None


def read_exif_camera(path: str | Path) -> ExifCamera | None:
    """Make, model, focal length (mm) and frame size (px) from a photo's EXIF; None when the
    photo carries no EXIF that piexif can read."""
    try:
        exif = piexif.load(str(path))
    except Exception:   # piexif raises ValueError / struct.error / InvalidImageDataError
        return None
    zeroth, ex = exif.get("0th") or {}, exif.get("Exif") or {}
    focal = None
    if piexif.ExifIFD.FocalLength in ex:
        try:
            num, den = ex[piexif.ExifIFD.FocalLength]
            focal = num / den if den and num > 0 else None
        except (TypeError, ValueError):
            focal = None
    w, h = ex.get(piexif.ExifIFD.PixelXDimension), ex.get(piexif.ExifIFD.PixelYDimension)
    return ExifCamera(_exif_text(zeroth.get(piexif.ImageIFD.Make)),
                      _exif_text(zeroth.get(piexif.ImageIFD.Model)), focal,
                      int(w) if isinstance(w, int) and w > 0 else None,
                      int(h) if isinstance(h, int) and h > 0 else None)


# The mission's lens and the photo's may differ by EXIF's rounding (DJI writes 3.61 for a
# 3.61 mm lens; others round to 0.1 mm) and no more: a different lens or zoom step is a
# different camera, whose photos the mission's intrinsics would project wrongly.
FOCAL_TOLERANCE = 0.03


def check_camera(path: str | Path, rgb_shape: tuple[int, ...], camera: CameraIntrinsics,
                 mission_source: str) -> None:
    """InputError naming both when the photo was not taken with the mission's camera: its
    pixels are another size (a 4:3 photo for a 16:9 mission camera, or the other way round),
    or its EXIF focal length differs by more than :data:`FOCAL_TOLERANCE`."""
    h, w = rgb_shape[:2]
    exif = read_exif_camera(path)
    seen = exif.describe(size=False) if exif is not None else "no EXIF"
    mission = (f"the mission camera is {camera.focal_length_mm:g} mm, "
               f"{camera.image_width_px} x {camera.image_height_px} px ([camera] in "
               f"{mission_source})")
    if (h, w) != (camera.image_height_px, camera.image_width_px):
        raise InputError(f"photo is {w} x {h} px ({seen}); {mission}; set [camera] "
                         "image_width_px / image_height_px to the photos' frame",
                         source=str(path))
    f = exif.focal_length_mm if exif is not None else None
    if f is not None and abs(f - camera.focal_length_mm) > FOCAL_TOLERANCE * camera.focal_length_mm:
        raise InputError(f"photo was taken at focal length {f:g} mm ({seen}); {mission}; "
                         "set [camera] focal_length_mm (and the sensor size) to the drone's "
                         "camera", source=str(path))


# ---------------------------------------------------------------------------------------------
# Writing


def _camera_dict(camera: CameraIntrinsics) -> dict:
    return {"sensor_width_mm": camera.sensor_width_mm,
            "sensor_height_mm": camera.sensor_height_mm,
            "focal_length_mm": camera.focal_length_mm,
            "image_width_px": camera.image_width_px,
            "image_height_px": camera.image_height_px}


def write_image(folder: str | Path, name: str, rgb: np.ndarray, position_enu, yaw_deg: float,
                pitch_deg: float, camera: CameraIntrinsics, frame: LocalFrame,
                labels: np.ndarray | None = None, xmp: DroneXmp | None = None) -> Path:
    """Write ``folder/name`` (JPEG with GPS EXIF) and its sidecar JSON, each atomically.

    ``labels`` (h, w) uint8, when given, goes to ``folder/labels/<stem>.png``; ``xmp``, when
    given, goes into the JPEG as the drone's XMP packet (:func:`drone_xmp_bytes`).
    Returns the JPEG path.
    """
    folder = Path(folder)
    pos = np.asarray(position_enu, dtype=np.float64).reshape(3)
    lat, lon, alt = (float(a[0]) for a in frame.to_geodetic(pos[None, :]))
    buf = io.BytesIO()
    extra = {"xmp": drone_xmp_bytes(xmp)} if xmp is not None else {}
    Image.fromarray(np.asarray(rgb, dtype=np.uint8)).save(
        buf, format="JPEG", quality=_JPEG_QUALITY, exif=gps_exif_bytes(lat, lon, alt, camera),
        **extra)
    path = folder / name
    if labels is not None:
        lbuf = io.BytesIO()
        Image.fromarray(np.asarray(labels, dtype=np.uint8)).save(lbuf, format="PNG")
        write_bytes(folder / LABELS_DIR / (path.stem + ".png"), lbuf.getvalue())
    write_json(path.with_suffix(".json"), {
        "image": name, "enu_m": [float(x) for x in pos], "lat_deg": lat, "lon_deg": lon,
        "alt_m": alt, "yaw_deg": float(yaw_deg), "pitch_deg": float(pitch_deg),
        "camera": _camera_dict(camera),
        "frame": {"origin_lat_deg": frame.origin_lat_deg, "origin_lon_deg": frame.origin_lon_deg,
                  "origin_alt_m": frame.origin_alt_m}})
    write_bytes(path, buf.getvalue())
    return path


# ---------------------------------------------------------------------------------------------
# Reading


def list_images(folder: str | Path) -> list[Path]:
    """JPEGs in ``folder`` sorted by name; InputError when there are none."""
    folder = Path(folder)
    if not folder.is_dir():
        raise InputError("image folder not found (expected a folder of JPEG photos)",
                         source=str(folder))
    paths = sorted(p for p in folder.iterdir() if p.is_file() and p.suffix in IMAGE_SUFFIXES)
    if not paths:
        raise InputError("no JPEG images (*.jpg, *.jpeg) in the folder", source=str(folder))
    return paths


def load_rgb(path: str | Path) -> np.ndarray:
    """(h, w, 3) uint8 pixels of an image file; InputError for empty / corrupt files."""
    path = Path(path)
    try:
        if path.stat().st_size == 0:
            raise InputError("empty image file (0 bytes); expected a JPEG photo", source=str(path))
        with Image.open(path) as im:
            im.load()
            return np.asarray(im.convert("RGB"))
    except InputError:
        raise
    except FileNotFoundError:
        raise InputError("image file not found", source=str(path)) from None
    except Exception as e:   # PIL raises UnidentifiedImageError, OSError, SyntaxError ...
        raise InputError(f"not a readable image ({e}); expected a JPEG photo",
                         source=str(path)) from None


def _read_sidecar(path: Path) -> dict | None:
    side = path.with_suffix(".json")
    if not side.exists():
        return None
    try:
        d = json.loads(side.read_text())
        if not isinstance(d, dict):
            raise ValueError("not a JSON object")
        return d
    except (ValueError, OSError) as e:
        raise InputError(f"unreadable pose sidecar ({e}); expected the JSON written with the "
                         "image (enu_m, lat_deg, lon_deg, alt_m, yaw_deg, pitch_deg, camera)",
                         source=str(side)) from None


def read_pose(path: str | Path, frame: LocalFrame) -> ImagePose:
    """Pose of one photo (see module docstring for the precedence of EXIF and sidecar)."""
    path = Path(path)
    side = _read_sidecar(path)
    gps = read_gps_exif(path)
    if gps is None and side is not None and all(k in side for k in ("lat_deg", "lon_deg",
                                                                     "alt_m")):
        try:
            gps = (float(side["lat_deg"]), float(side["lon_deg"]), float(side["alt_m"]))
        except (TypeError, ValueError):
            gps = None
    if gps is None:
        raise InputError("no GPS position: neither EXIF GPSLatitude/GPSLongitude nor a sidecar "
                         f"{path.with_suffix('.json').name} with lat_deg/lon_deg/alt_m; every "
                         "exploration image needs its GNSS position", source=str(path))
    lat, lon, alt = gps
    enu = frame.to_enu(lat, lon, alt)[0]
    yaw = pitch = cam = None
    if side is not None:
        try:
            yaw = float(side["yaw_deg"]) if "yaw_deg" in side else None
            pitch = float(side["pitch_deg"]) if "pitch_deg" in side else None
            if isinstance(side.get("camera"), dict):
                c = side["camera"]
                cam = CameraIntrinsics(float(c["sensor_width_mm"]), float(c["sensor_height_mm"]),
                                       float(c["focal_length_mm"]), int(c["image_width_px"]),
                                       int(c["image_height_px"]))
        except (KeyError, TypeError, ValueError) as e:
            raise InputError(f"bad pose field ({e!r}); allowed: numbers yaw_deg, pitch_deg and "
                             "a camera table with the mission's [camera] keys",
                             source=str(path.with_suffix(".json"))) from None
    attitude_from = "sidecar" if yaw is not None and pitch is not None else None
    if attitude_from is None:
        xmp = read_drone_xmp(path)
        if xmp is not None and xmp.gimbal_yaw_deg is not None \
                and xmp.gimbal_pitch_deg is not None:
            yaw, pitch, attitude_from = xmp.gimbal_yaw_deg % 360.0, xmp.gimbal_pitch_deg, "xmp"
    return ImagePose(name=path.name, position_enu=enu, lat_deg=lat, lon_deg=lon, alt_m=alt,
                     yaw_deg=yaw, pitch_deg=pitch, camera=cam, attitude_from=attitude_from)


def read_label_image(folder: str | Path, name: str, shape: tuple[int, int]) -> np.ndarray:
    """(h, w) uint8 rendered label image of photo ``name``; InputError if missing / wrong size."""
    p = Path(folder) / LABELS_DIR / (Path(name).stem + ".png")
    if not p.exists():
        raise InputError("rendered label image missing (--labels-from-render needs the "
                         "labels/ folder that `gcs render-exploration` writes)", source=str(p))
    try:
        with Image.open(p) as im:
            lab = np.asarray(im)
    except Exception as e:
        raise InputError(f"not a readable PNG label image ({e})", source=str(p)) from None
    if lab.ndim != 2 or lab.shape != tuple(shape):
        raise InputError(f"label image is {lab.shape}, the photo is {tuple(shape)}; expected a "
                         "single-channel PNG of the photo's size", source=str(p))
    return lab.astype(np.uint8)
