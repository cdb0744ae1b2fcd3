"""XMP packets of other writers than DJI (issue 18): Autel Robotics (EVO II; newer firmware
writes DJI's property names under the prefix ``drone:``, bound to DJI's namespace URI, beside
``tiff:Make="Autel Robotics"``; a namespace of Autel's own domain is read too), Parrot, Pix4D
and senseFly. The packets are synthetic, written as those writers lay them out, in photos
made with the project's own EXIF writer."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from test_real_survey import insert_xmp
from ul14tools.sources.exif import GpsFix, write_geotagged
from ul14tools.sources.xmp import read_xmp

DJI_NS = "http://www.dji.com/drone-dji/1.0/"


def _packet(namespaces: dict[str, str], attrs: dict[str, str], about: str = "") -> bytes:
    ns = " ".join(f'xmlns:{p}="{uri}"' for p, uri in namespaces.items())
    body = "\n    ".join(f'{k}="{v}"' for k, v in attrs.items())
    return (f'<?xpacket begin="\ufeff" id="W5M0MpCehiHzreSzNTczkc9d"?>\n'
            '<x:xmpmeta xmlns:x="adobe:ns:meta/">\n'
            ' <rdf:RDF xmlns:rdf="http://www.w3.org/1999/02/22-rdf-syntax-ns#">\n'
            f'  <rdf:Description rdf:about="{about}" {ns}\n    {body}/>\n'
            ' </rdf:RDF>\n</x:xmpmeta>\n<?xpacket end="w"?>').encode("utf-8")


def _photo(tmp_path: Path, packet: bytes) -> Path:
    path = tmp_path / "IMG_0001.JPG"
    write_geotagged(path, np.full((16, 16, 3), 128, np.uint8), GpsFix(30.1, 120.2, 512.0))
    insert_xmp(path, packet)
    return path


def test_autel_evo_ii_drone_prefix_in_djis_namespace(tmp_path):
    path = _photo(tmp_path, _packet(
        {"tiff": "http://ns.adobe.com/tiff/1.0/", "drone": DJI_NS},
        {"tiff:Make": "Autel Robotics", "tiff:Model": "XT705", "drone:AbsoluteAltitude": "+513.00",
         "drone:RelativeAltitude": "+80.30", "drone:GpsLongtitude": "120.2",
         "drone:GimbalYawDegree": "-148.96", "drone:FlightYawDegree": "-150.10",
         "drone:GimbalPitchDegree": "-90.00"}, about="DJI"))
    facts = read_xmp(path)
    assert facts.relative_altitude.value == pytest.approx(80.3)
    assert facts.absolute_altitude.value == pytest.approx(513.0)
    assert facts.heading.value == pytest.approx(-148.96)  # the gimbal before the aircraft
    assert facts.heading.source == "XMP drone-dji:GimbalYawDegree"


def test_autel_in_a_namespace_of_its_own_domain(tmp_path):
    path = _photo(tmp_path, _packet(
        {"drone": "http://www.autelrobotics.com/drone/1.0/"},
        {"drone:RelativeAltitude": "90.5", "drone:AbsoluteAltitude": "602.5", "drone:Yaw": "12.5"},
        about="Autel Robotics Meta Data"))
    facts = read_xmp(path)
    assert (facts.relative_altitude.value, facts.relative_altitude.source) == (90.5, "XMP Autel RelativeAltitude")
    assert (facts.absolute_altitude.value, facts.absolute_altitude.source) == (602.5, "XMP Autel AbsoluteAltitude")
    assert (facts.heading.value, facts.heading.source) == (12.5, "XMP Autel Yaw")


def test_autel_gimbal_yaw_wins_over_its_aircraft_yaw_and_plain_yaw(tmp_path):
    path = _photo(tmp_path, _packet(
        {"a": "http://www.autelrobotics.com/drone/1.0/"},
        {"a:Yaw": "1.0", "a:FlightYawDegree": "2.0", "a:GimbalYawDegree": "3.0"}))
    assert read_xmp(path).heading.value == 3.0


def test_older_autel_firmware_camera_yaw_in_pix4ds_namespace(tmp_path):
    path = _photo(tmp_path, _packet(
        {"Camera": "http://pix4d.com/camera/1.0/"},
        {"Camera:Yaw": "271.25", "Camera:Pitch": "0.00", "Camera:Roll": "0.10"},
        about="Autel Robotics Meta Data"))
    facts = read_xmp(path)
    assert (facts.heading.value, facts.heading.source) == (271.25, "XMP Camera:Yaw")
    assert facts.relative_altitude is None


def test_a_drone_prefix_of_an_unknown_namespace_is_not_read(tmp_path):
    """Matched by namespace, never by prefix: ``drone:`` of some other writer is not Autel's."""
    path = _photo(tmp_path, _packet({"drone": "http://www.example.com/drone/1.0/"},
                                    {"drone:RelativeAltitude": "80.0", "drone:GimbalYawDegree": "5"}))
    facts = read_xmp(path)
    assert facts.relative_altitude is None and facts.heading is None


def test_an_autel_height_that_is_not_a_number_names_the_file_and_tag(tmp_path):
    path = _photo(tmp_path, _packet({"drone": "http://www.autelrobotics.com/drone/1.0/"},
                                    {"drone:RelativeAltitude": "eighty"}))
    with pytest.raises(ValueError, match=rf"{path}: XMP Autel RelativeAltitude 'eighty' is not a number"):
        read_xmp(path)
