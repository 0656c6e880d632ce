"""sdprep align and sdprep osm-bbox through CliRunner."""

from __future__ import annotations

import http.server
import json
import threading

import pytest
from click.testing import CliRunner
from sdprep_cli.main import cli

from sdprep.records import AlignmentRecord


def read_record(align_dir, city="boston-seaport"):
    path = align_dir / "alignment" / f"{city}.json"
    return AlignmentRecord.from_dict(json.loads(path.read_text()), source=str(path))


def run_align(dataroot, osm, out, *extra, city="boston"):
    """``sdprep align --city CITY --dataroot DATAROOT --osm OSM --out OUT [extra]`` through CliRunner."""
    args = ["align", "--city", city, "--dataroot", str(dataroot), "--osm", str(osm), "--out", str(out)]
    return CliRunner().invoke(cli, [*args, *extra])


def one_error_line(result):
    lines = [ln for ln in result.output.splitlines() if ln.strip()]
    assert result.exit_code == 2, result.output
    assert len(lines) == 1 and lines[0].startswith("sdprep: error: "), result.output
    assert "Traceback" not in result.output
    return lines[0]


def test_align_refine_prints_the_summary_and_writes_the_outputs(tmp_path, boston_world):
    out = tmp_path / "align"
    pbf = boston_world.osm_paths[1]
    result = run_align(boston_world.dataroot, pbf, out, "--dataset", "nuscenes", "--refine")
    assert result.exit_code == 0, result.output
    for text in (
        "method mercator, k = 1.35282",
        "ways read 29, kept 7",
        "highway=footway",
        "refinement accepted",
        "residual before: median",
        "residual after : median",
    ):
        assert text in result.output
    record = read_record(out)
    # the world injected 6.0 / -4.0 m, 0.4 deg (tests/conftest.py); --refine must find it
    assert abs(record.refinement.dx_m - 6.0) < 0.3 and abs(record.refinement.yaw_deg - 0.4) < 0.05
    assert record.refine.requested and record.refine.accepted
    assert (out / "skeleton" / "boston-seaport.parquet").is_file()


def test_align_without_refine_warns_about_a_large_residual(tmp_path, boston_world):
    result = run_align(boston_world.dataroot, boston_world.osm_paths[0], tmp_path / "a")
    assert result.exit_code == 0, result.output
    assert "WARNING: residual median" in result.output and "try --refine" in result.output


def test_align_help_shows_the_library_defaults(options_help, help_defaults):
    assert "[mercator|paper|local|naive]" in options_help("align")["--method"]
    # the bounds, margin and spacing of docs/align.md: |t| <= 30 m, |yaw| <= 2 deg, |scale - 1| <= 1 %,
    # ways within 300 m of the map, a point every 2 m; the local correction on top of --refine
    assert help_defaults("align") == {
        "--dataset": "nuscenes",
        "--city": "boston-seaport",
        "--method": "mercator",
        "--refine": "no-refine",
        "--max-shift": "30.0",
        "--max-yaw": "2.0",
        "--max-scale": "0.01",
        "--margin": "300.0; x>=0",
        "--spacing": "2.0; x>0",
        "--correction": "local",
    }


def test_align_spacing_sets_how_densely_the_residual_is_sampled(tmp_path, boston_world):
    def run(out, *extra):
        result = run_align(boston_world.dataroot, boston_world.osm_paths[0], out, *extra)
        assert result.exit_code == 0, result.output
        return read_record(out)

    dense = run(tmp_path / "dense")
    sparse = run(tmp_path / "sparse", "--spacing", "4")
    # the same centrelines sampled every 4 m instead of every 2 m: about half the points
    ratio = sparse.residual_before_m.n / dense.residual_before_m.n
    assert 0.45 < ratio < 0.55, (sparse.residual_before_m, dense.residual_before_m)
    bad = run_align(boston_world.dataroot, boston_world.osm_paths[0], tmp_path / "zero", "--spacing", "0")
    assert not (tmp_path / "zero").exists()
    assert bad.exit_code == 2 and "--spacing" in bad.output and "0.0" in bad.output


def test_align_bad_inputs_are_one_line_exit_2(tmp_path, boston_world, shared_data):
    base = [
        "align",
        "--city",
        "boston",
        "--dataroot",
        str(boston_world.dataroot),
        "--out",
        str(tmp_path / "o"),
    ]
    run = CliRunner().invoke
    line = one_error_line(run(cli, [*base, "--osm", str(tmp_path / "missing.osm.pbf")]))
    assert "missing.osm.pbf not found" in line
    corrupt = tmp_path / "corrupt.osm.gz"
    corrupt.write_bytes(b"this is not gzip")
    assert "could not be read" in one_error_line(run(cli, [*base, "--osm", str(corrupt)]))
    line = one_error_line(run(cli, [*base, "--osm", str(shared_data / "osm" / "finland-test.osm.pbf")]))
    assert (
        "has road ways in lat 60.52" in line
        and "boston-seaport needs lat 42.33" in line
        and "osm-bbox" in line
    )
    line = one_error_line(
        run(cli, [*base[:2], "atlantis", *base[3:], "--osm", str(boston_world.osm_paths[0])])
    )
    assert "unknown nuScenes city 'atlantis'" in line and "boston-seaport (boston)" in line
    no_map = tmp_path / "empty_root"
    no_map.mkdir()
    line = one_error_line(
        run(
            cli,
            [
                "align",
                "--city",
                "boston",
                "--dataroot",
                str(no_map),
                "--osm",
                str(boston_world.osm_paths[0]),
                "--out",
                str(tmp_path / "o"),
            ],
        )
    )
    assert "maps/expansion/boston-seaport.json not found" in line
    assert not (tmp_path / "o" / "alignment").exists()


def test_osm_bbox_prints_the_query_and_the_osmium_line():
    result = CliRunner().invoke(cli, ["osm-bbox", "--city", "boston"])
    assert result.exit_code == 0
    assert "boston-seaport: lon -71.06" in result.output
    assert 'way["highway"](42.33' in result.output and "osmium extract -b -71.06" in result.output


class _Canned(http.server.BaseHTTPRequestHandler):
    body = b"<?xml version='1.0'?>\n<osm version='0.6'><node id='1' lat='42.34' lon='-71.05'/></osm>\n"
    seen: list[bytes] = []

    def do_POST(self):  # noqa: N802
        _Canned.seen.append(self.rfile.read(int(self.headers["Content-Length"])))
        self.send_response(200)
        self.send_header("Content-Type", "application/osm3s+xml")
        self.end_headers()
        self.wfile.write(self.body)

    def log_message(self, *args):
        pass


@pytest.fixture()
def overpass():
    server = http.server.HTTPServer(("127.0.0.1", 0), _Canned)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    yield f"http://127.0.0.1:{server.server_port}/api/interpreter"
    server.shutdown()


def test_osm_bbox_download_from_a_local_overpass(tmp_path, overpass):
    out = tmp_path / "boston.osm"
    result = CliRunner().invoke(
        cli, ["osm-bbox", "--city", "boston", "--download", overpass, "--out", str(out)]
    )
    assert result.exit_code == 0, result.output
    assert out.read_bytes() == _Canned.body
    assert b"highway" in _Canned.seen[-1]
    dead = CliRunner().invoke(
        cli,
        [
            "osm-bbox",
            "--city",
            "boston",
            "--download",
            "http://127.0.0.1:9/x",
            "--out",
            str(tmp_path / "y.osm"),
        ],
    )
    assert dead.exit_code == 2 and "Traceback" not in dead.output
    assert (
        dead.output.strip()
        .splitlines()[-1]
        .startswith("sdprep: error: could not download from http://127.0.0.1:9")
    )
    assert not (tmp_path / "y.osm").exists()
