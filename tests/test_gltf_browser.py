"""glTF export read by a real client: three.js's GLTFLoader (the vendored r187) in headless Chromium.

After loading and playing the animation to a frame's time, every joint's world position and the
two ends of every stick-figure bone (skinned by three.js) must be where our forward kinematics
puts them, to 1e-4 of the figure's height. The other way: what three.js's GLTFExporter writes of
a loaded file, mlmg reads back to the BVH's world positions.
"""

from __future__ import annotations

import base64

import numpy as np
import pytest
from conftest import REPO
from test_gltf import SCALE, classic_clip, figure_height, synthesized  # noqa: F401 - fixtures
from test_viewer_browser import CHROMIUM, CHROMIUM_ARGS, pytestmark, sync_api  # noqa: F401 - the browser marks

from mlmg.motion.clip import Clip
from mlmg.motion.gltf import save_gltf, stick_figure
from mlmg.motion.gltf_read import load_gltf

STATIC = REPO / "src" / "mlmg" / "apps" / "server" / "static"
EXPORTER = REPO / "tests" / "vendor" / "three" / "GLTFExporter.js"  # not shipped: the tests' only
ORIGIN = "http://mlmg.test"
PAGE = """<!doctype html><html><head><script type="importmap">
{"imports": {"three": "/static/vendor/three/three.module.js", "three/addons/": "/static/vendor/three/addons/"}}
</script></head><body></body></html>"""
# Load the file, play its one animation to each time, read every joint and every skinned vertex
SAMPLE = """async ({url, times, joints}) => {
  const THREE = await import('three');
  const { GLTFLoader } = await import('three/addons/loaders/GLTFLoader.js');
  const gltf = await new GLTFLoader().loadAsync(url);
  const count = gltf.parser.json.nodes.length;
  const nodes = await Promise.all([...Array(count).keys()].map(i => gltf.parser.getDependency('node', i)));
  let mesh = null;
  gltf.scene.traverse(o => { if (o.isSkinnedMesh) mesh = o; });
  const mixer = new THREE.AnimationMixer(gltf.scene);
  const action = mixer.clipAction(gltf.animations[0]);
  action.setLoop(THREE.LoopOnce);
  action.clampWhenFinished = true;
  action.play();
  const v = new THREE.Vector3();
  const out = {joints: [], vertices: [], duration: gltf.animations[0].duration};
  for (const t of times) {
    mixer.setTime(t);
    gltf.scene.updateMatrixWorld(true);
    out.joints.push(nodes.slice(0, joints).map(o => o.getWorldPosition(v).toArray()));
    const vertices = [];
    for (let i = 0; i < mesh.geometry.attributes.position.count; i++) {
      mesh.getVertexPosition(i, v);
      vertices.push(v.applyMatrix4(mesh.matrixWorld).toArray());
    }
    out.vertices.push(vertices);
  }
  return out;
}"""


@pytest.fixture(scope="module")
def page():
    """A blank page that can import the vendored three.js; files are served from memory or disk."""
    files: dict[str, bytes] = {}

    def serve(route):
        path = route.request.url.removeprefix(ORIGIN)
        if path == "/":
            return route.fulfill(body=PAGE, content_type="text/html")
        if path == "/static/vendor/three/addons/exporters/GLTFExporter.js":
            return route.fulfill(path=EXPORTER, content_type="text/javascript")
        if path in files:
            return route.fulfill(body=files[path], content_type="model/gltf-binary")
        return route.fulfill(path=STATIC / path.removeprefix("/static/"))

    with sync_api.sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        tab = browser.new_page()
        tab.route(ORIGIN + "/**", serve)
        tab.goto(ORIGIN + "/")
        tab.files = files
        yield tab
        browser.close()


def served(which: str, request, page, tmp_path) -> Clip:
    """The clip ``which`` names, saved as GLB and served at /{which}.glb."""
    clip = request.getfixturevalue("synthesized").clip if which == "synthesized" else request.getfixturevalue(
        "classic_clip")
    path = tmp_path / "clip.glb"
    save_gltf(clip, path, scale=SCALE)
    page.files[f"/{which}.glb"] = path.read_bytes()
    return clip


@pytest.mark.parametrize("which", ["synthesized", "classic"])
def test_threejs_puts_every_joint_and_bone_where_our_fk_does(which, request, page, tmp_path):
    clip = served(which, request, page, tmp_path)
    frames = sorted({0, 1, clip.n_frames // 3, 2 * clip.n_frames // 3, clip.n_frames - 1})
    times = [f / clip.fps for f in frames]
    got = page.evaluate(SAMPLE, {"url": f"{ORIGIN}/{which}.glb", "times": times, "joints": clip.skeleton.n_joints})
    assert got["duration"] == pytest.approx((clip.n_frames - 1) / clip.fps, rel=1e-6)

    world_rot, world_pos = clip.global_transforms()
    world_pos = world_pos * SCALE
    rest = clip.skeleton.rest_positions() * SCALE
    vertices, _, bound_to = stick_figure(clip.skeleton)
    # each vertex follows its joint rigidly from the rest pose (offsets, no rotation)
    offsets = vertices * SCALE - rest[bound_to]
    skinned = world_pos[:, bound_to] + np.einsum("fvab,vb->fva", world_rot[:, bound_to], offsets)
    tolerance = 1e-4 * figure_height(clip, SCALE)
    joints_err = np.abs(np.array(got["joints"]) - world_pos[frames]).max()
    bones_err = np.abs(np.array(got["vertices"]) - skinned[frames]).max()
    assert joints_err <= tolerance, joints_err / figure_height(clip, SCALE)
    assert bones_err <= tolerance, bones_err / figure_height(clip, SCALE)


# Load a file and write it again with GLTFExporter (its scene, skin and animation), as base64
EXPORT = """async ({url}) => {
  const { GLTFLoader } = await import('three/addons/loaders/GLTFLoader.js');
  const { GLTFExporter } = await import('three/addons/exporters/GLTFExporter.js');
  const gltf = await new GLTFLoader().loadAsync(url);
  const options = {binary: true, animations: gltf.animations};
  const glb = new Uint8Array(await new GLTFExporter().parseAsync(gltf.scene, options));
  let text = '';
  for (let i = 0; i < glb.length; i += 32768) text += String.fromCharCode(...glb.subarray(i, i + 32768));
  return btoa(text);
}"""


@pytest.mark.parametrize("which", ["synthesized", "classic"])
def test_mlmg_reads_what_threejs_exports_to_the_bvh_world_positions(which, request, page, tmp_path):
    clip = served(which, request, page, tmp_path)
    exported = tmp_path / "three.glb"
    exported.write_bytes(base64.b64decode(page.evaluate(EXPORT, {"url": f"{ORIGIN}/{which}.glb"})))
    (back,) = load_gltf(exported)
    assert back.n_frames == clip.n_frames and back.fps == pytest.approx(clip.fps, rel=1e-4)
    index = [back.skeleton.index(name) for name in clip.skeleton.names]
    err = np.abs(back.positions()[:, index] - clip.positions() * SCALE).max()
    assert err <= 1e-4 * figure_height(clip, SCALE), err / figure_height(clip, SCALE)
