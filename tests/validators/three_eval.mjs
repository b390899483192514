// What three.js itself shows of a glTF/GLB file: its own GLTFLoader, AnimationMixer and
// SkinnedMesh code, run in Node.js instead of a browser.
//
// usage: node three_eval.mjs FILE [TIME...]
//   -> stdout: one JSON object:
//   {
//     "revision": "187",            three.REVISION
//     "clips": n,                   animations the loader built
//     "duration": s,                animation 0's AnimationClip.duration (null: no animation)
//     "action_times": [...],        animation 0's action.time after each of 12 mixer.update(1/60)
//                                   calls with the default settings (LoopRepeat), as a page's
//                                   render loop runs it (a zero duration makes it NaN -> null)
//     "times": [...],               the requested times
//     "bones": [{name, gltf_name, node, rest: [16], world: [T][16]}],  every Bone of the scene
//     "skins": [{nodes: [...], names: [...]}],               each glTF skin as three's Skeleton
//     "meshes": [{name, node, mesh, primitive, skinned, bones (the nodes of its Skeleton),
//                 morph_influences, count,
//                 local: [3V], rest: [3V], world: [T][3V]}]  every Mesh and SkinnedMesh
//   }
//   Bone matrices are world Matrix4.elements (column-major); `gltf_name` is the node's name in
//   the file (three sanitises `name`: PropertyBinding.sanitizeNodeName drops `[].:/`); `node`,
//   `mesh` and `primitive` are glTF indices from parser.associations; `local` is the raw
//   POSITION attribute; `rest` is the world pose at the nodes' own transforms in the file
//   (before the mixer touches them), `world` the pose at each requested time.
//
// Posing at each requested time: animation 0 plays once and clamps at its end
// (LoopOnce + clampWhenFinished, so that the last key is shown and not wrapped back to the
// first); the action is reset and the mixer set to the time (`mixer.setTime(t)`), then
// `scene.updateMatrixWorld(true)`. Vertex positions are what three's own raycasting and
// bounding-box code uses: `mesh.getVertexPosition(i, v)` (morph targets at the mesh's
// influences, then -- for a SkinnedMesh, since r15x SkinnedMesh.getVertexPosition calls
// applyBoneTransform itself -- the skinning, giving the mesh's local space; calling
// applyBoneTransform again would skin twice) and `v.applyMatrix4(mesh.matrixWorld)`.
// GLTFLoader binds each SkinnedMesh with an identity bind matrix in the attached mode, so the
// mesh node's own transform cancels out, as the glTF specification requires.
//
// Stubbed, because Node.js has no browser image or file APIs (none of it affects geometry,
// skins or animations):
// - `self` is set to `globalThis` (GLTFLoader reads `self.URL` before decoding an image).
// - Images: the parser's texture loader is replaced by one that returns an empty Texture
//   without decoding (Node has neither `createImageBitmap` nor an <img> element), so
//   materials keep their texture slots and nothing is reported as failed.
// - Buffers: the parser's file loader (fetch, which knows no local paths) is replaced by one
//   that decodes `data:` URIs and reads relative URIs from the file's own folder.
import fs from "node:fs";
import path from "node:path";
import * as THREE from "three";
import { GLTFLoader } from "three/examples/jsm/loaders/GLTFLoader.js";

if (typeof globalThis.self === "undefined") globalThis.self = globalThis;

const [file, ...timeArgs] = process.argv.slice(2);
if (!file) {
  process.stderr.write("usage: node three_eval.mjs FILE [TIME...]\n");
  process.exit(2);
}
const times = timeArgs.map(Number);
const folder = path.dirname(path.resolve(file));

const imageStub = {
  load(url, onLoad) {
    onLoad(new THREE.Texture());
  },
  setCrossOrigin() { return this; },
  setWithCredentials() { return this; },
  setRequestHeader() { return this; },
  setPath() { return this; },
};

const fileStub = {
  load(url, onLoad, onProgress, onError) {
    try {
      if (url.startsWith("data:")) {
        const comma = url.indexOf(",");
        const meta = url.slice(5, comma);
        const body = url.slice(comma + 1);
        const bytes = meta.endsWith(";base64")
          ? Buffer.from(body, "base64")
          : Buffer.from(decodeURIComponent(body), "latin1");
        onLoad(bytes.buffer.slice(bytes.byteOffset, bytes.byteOffset + bytes.byteLength));
      } else {
        const full = path.resolve(folder, decodeURIComponent(url));
        if (path.relative(folder, full).startsWith("..")) throw new Error(`${url} leaves ${folder}`);
        const bytes = fs.readFileSync(full);
        onLoad(bytes.buffer.slice(bytes.byteOffset, bytes.byteOffset + bytes.byteLength));
      }
    } catch (error) {
      onError(error);
    }
  },
  setRequestHeader() { return this; },
};

function parse(bytes) {
  const loader = new GLTFLoader();
  loader.register((parser) => {
    parser.textureLoader = imageStub;
    parser.fileLoader = fileStub;
    return { name: "sketchanim_node_stubs" };
  });
  return new Promise((resolve, reject) => loader.parse(bytes, "", resolve, reject));
}

function nodeOf(parser, object) {
  for (let o = object; o; o = o.parent) {
    const a = parser.associations.get(o);
    if (a && a.nodes !== undefined) return a.nodes;
  }
  return null;
}

const bytes = fs.readFileSync(file);
const gltf = await parse(bytes.buffer.slice(bytes.byteOffset, bytes.byteOffset + bytes.byteLength));
const { scene, parser } = gltf;
const clip = gltf.animations[0];

const bones = [];
const meshes = [];
scene.traverse((o) => {
  if (o.isBone) bones.push(o);
  if (o.isMesh) meshes.push(o);
});

const out = {
  revision: THREE.REVISION,
  clips: gltf.animations.length,
  duration: clip ? clip.duration : null,
  action_times: [],
  times,
  bones: bones.map((b) => ({
    name: b.name,
    gltf_name: b.userData.name ?? null,
    node: nodeOf(parser, b),
    rest: [],
    world: [],
  })),
  skins: (await parser.getDependencies("skin")).map((s) => ({
    nodes: s.bones.map((b) => nodeOf(parser, b)),
    names: s.bones.map((b) => b.userData.name ?? b.name),
  })),
  meshes: meshes.map((m) => {
    const a = parser.associations.get(m) || {};
    const position = m.geometry.attributes.position;
    return {
      name: m.name,
      node: nodeOf(parser, m),
      mesh: a.meshes ?? null,
      primitive: a.primitives ?? null,
      skinned: m.isSkinnedMesh === true,
      bones: m.isSkinnedMesh ? m.skeleton.bones.map((b) => nodeOf(parser, b)) : [],
      morph_influences: m.morphTargetInfluences ? Array.from(m.morphTargetInfluences) : [],
      count: position.count,
      local: Array.from({ length: position.count * 3 }, (_, k) =>
        position.getComponent(Math.floor(k / 3), k % 3),
      ),
      rest: [],
      world: [],
    };
  }),
};

if (clip) {
  // As a page runs it: default action settings, one update per displayed frame.
  const probe = new THREE.AnimationMixer(scene);
  const action = probe.clipAction(clip);
  action.play();
  for (let i = 0; i < 12; i++) {
    probe.update(1 / 60);
    out.action_times.push(action.time);
  }
  probe.stopAllAction();
  probe.uncacheRoot(scene);
}

const mixer = clip ? new THREE.AnimationMixer(scene) : null;
const action = clip ? mixer.clipAction(clip) : null;
if (action) {
  action.setLoop(THREE.LoopOnce, 1);
  action.clampWhenFinished = true;
}
const v = new THREE.Vector3();
function sample(key) {
  scene.updateMatrixWorld(true);
  bones.forEach((b, i) => out.bones[i][key].push(Array.from(b.matrixWorld.elements)));
  meshes.forEach((m, i) => {
    const count = m.geometry.attributes.position.count;
    const world = new Array(count * 3);
    for (let k = 0; k < count; k++) {
      m.getVertexPosition(k, v).applyMatrix4(m.matrixWorld);
      world[3 * k] = v.x;
      world[3 * k + 1] = v.y;
      world[3 * k + 2] = v.z;
    }
    out.meshes[i][key].push(world);
  });
}

sample("rest"); // the nodes' own transforms in the file, before any animation
for (const t of times) {
  if (action) {
    action.reset().play();
    mixer.setTime(t);
  }
  sample("world");
}
for (const entry of [...out.bones, ...out.meshes]) entry.rest = entry.rest[0];

process.stdout.write(JSON.stringify(out));
