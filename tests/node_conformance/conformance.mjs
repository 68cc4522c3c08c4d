// A conformance client of the cube3.v1 service in Node.js (@grpc/grpc-js + @grpc/proto-loader),
// written from proto/cube3/v1/*.proto and docs/service.md alone: no generated code, no Python.
//
//   node conformance.mjs --address HOST:PORT --protos PROTO_ROOT [--token TOKEN]
//                        [--other-token TOKEN --viewer-token TOKEN]
// (--token and --other-token: two producers; --viewer-token: a viewer; with them, the ownership
// rules across principals are checked too.)
//
// Each case prints one line; the last line is a JSON summary (cases, frames, latencies, the
// status code of every bad request). Exit code 0 only when every case passed.
import { createRequire } from "node:module";
import { inflateSync } from "node:zlib";
import { performance } from "node:perf_hooks";

const require = createRequire(import.meta.url);
const grpc = require("@grpc/grpc-js");
const protoLoader = require("@grpc/proto-loader");
const jpeg = require("jpeg-js");

const args = Object.fromEntries(process.argv.slice(2).reduce((acc, a, i, all) => {
  if (a.startsWith("--")) acc.push([a.slice(2), all[i + 1]]);
  return acc;
}, []));
const ADDRESS = args.address;
const TOKEN = args.token || "";

const LOAD = { keepCase: true, longs: Number, enums: String, defaults: true, oneofs: true };
function load(file, includeDirs) {
  return grpc.loadPackageDefinition(protoLoader.loadSync(file, { ...LOAD, includeDirs }));
}
const cube3 = load(["cube3/v1/render.proto", "cube3/v1/acquisition.proto"], [args.protos]).cube3.v1;
const healthProto = load("health/v1/health.proto",
  [require.resolve("grpc-health-check/package.json").replace(/package\.json$/, "proto")]).grpc.health.v1;
const reflectionRoot = require.resolve("@grpc/reflection/package.json").replace(/package\.json$/, "build/proto");
const reflectionProto = load("grpc/reflection/v1/reflection.proto", [reflectionRoot]).grpc.reflection.v1;

const creds = grpc.credentials.createInsecure();
const opts = { "grpc.max_receive_message_length": 64 << 20 };
const render = new cube3.RenderService(ADDRESS, creds, opts);
const acquisition = new cube3.AcquisitionService(ADDRESS, creds, opts);
const health = new healthProto.Health(ADDRESS, creds);
const reflection = new reflectionProto.ServerReflection(ADDRESS, creds);

function meta(token = TOKEN) {
  const m = new grpc.Metadata();
  if (token) m.set("authorization", `Bearer ${token}`);
  return m;
}
const unary = (client, method, req, token) => new Promise((resolve, reject) => {
  client[method](req, meta(token), { deadline: Date.now() + 30000 }, (err, res) => (err ? reject(err) : resolve(res)));
});
const CODE = Object.fromEntries(Object.entries(grpc.status).map(([k, v]) => [v, k]));

// ---------------------------------------------------------------- helpers from the protos' text
// CRC-32C (Castagnoli), as UploadHeader.crc32c and StepSlab.crc32c say; check value 0xE3069283.
const CRC_TABLE = new Uint32Array(256).map((_, n) => {
  let c = n;
  for (let k = 0; k < 8; k++) c = c & 1 ? 0x82f63b78 ^ (c >>> 1) : c >>> 1;
  return c >>> 0;
});
function crc32c(buf, crc = 0) {
  crc = ~crc >>> 0;
  for (let i = 0; i < buf.length; i++) crc = CRC_TABLE[(crc ^ buf[i]) & 0xff] ^ (crc >>> 8);
  return ~crc >>> 0;
}

// A PNG decoder for the server's frames (8-bit RGB / RGBA, no interlace): zlib + unfiltering.
function decodePng(buf) {
  if (buf.readUInt32BE(0) !== 0x89504e47) throw new Error("not a PNG");
  let off = 8, width = 0, height = 0, channels = 0;
  const idat = [];
  while (off < buf.length) {
    const len = buf.readUInt32BE(off), type = buf.toString("latin1", off + 4, off + 8);
    const body = buf.subarray(off + 8, off + 8 + len);
    if (type === "IHDR") {
      width = body.readUInt32BE(0); height = body.readUInt32BE(4);
      if (body[8] !== 8 || body[12] !== 0) throw new Error(`PNG bit depth ${body[8]} / interlace ${body[12]}`);
      channels = { 2: 3, 6: 4, 0: 1, 4: 2 }[body[9]];
    } else if (type === "IDAT") idat.push(body);
    off += 12 + len;
  }
  const raw = inflateSync(Buffer.concat(idat)), stride = width * channels;
  const out = Buffer.alloc(height * stride);
  for (let y = 0; y < height; y++) {
    const f = raw[y * (stride + 1)], src = raw.subarray(y * (stride + 1) + 1, (y + 1) * (stride + 1));
    for (let x = 0; x < stride; x++) {
      const a = x >= channels ? out[y * stride + x - channels] : 0;
      const b = y > 0 ? out[(y - 1) * stride + x] : 0;
      const c = x >= channels && y > 0 ? out[(y - 1) * stride + x - channels] : 0;
      const p = a + b - c, pa = Math.abs(p - a), pb = Math.abs(p - b), pc = Math.abs(p - c);
      const pred = [0, a, b, (a + b) >> 1, pa <= pb && pa <= pc ? a : pb <= pc ? b : c][f];
      out[y * stride + x] = (src[x] + pred) & 0xff;
    }
  }
  return { width, height, channels, data: out };
}

// ---------------------------------------------------------------- the cases
const results = [];
const summary = { cases: 0, failed: 0, frames: 0, bad_requests: {} };
async function check(name, fn) {
  const t0 = performance.now();
  try {
    const detail = await fn();
    results.push({ name, ok: true });
    console.log(`ok   ${name} (${(performance.now() - t0).toFixed(0)} ms)${detail ? `: ${detail}` : ""}`);
  } catch (err) {
    results.push({ name, ok: false });
    summary.failed += 1;
    console.log(`FAIL ${name}: ${err && err.stack ? err.stack : err}`);
  }
  summary.cases += 1;
}
function assert(cond, what) { if (!cond) throw new Error(`assertion failed: ${what}`); }
async function refused(name, expected, promise) {
  try {
    await promise;
  } catch (err) {
    summary.bad_requests[name] = CODE[err.code];
    assert(err.code === grpc.status[expected], `${name}: expected ${expected}, got ${CODE[err.code]}: ${err.details}`);
    return `${expected}: ${err.details.slice(0, 100)}`;
  }
  throw new Error(`${name}: the server accepted it`);
}

const N = 32;  // the uploaded volume: (nx, ny, nz) = (N, N, N) uint16, a bright ball
function ballBytes() {
  const b = Buffer.alloc(N * N * N * 2);
  for (let z = 0; z < N; z++) for (let y = 0; y < N; y++) for (let x = 0; x < N; x++) {
    const r = Math.hypot(x - N / 2, y - N / 2, z - N / 2);
    b.writeUInt16LE(r < N / 3 ? 40000 : 1000, 2 * ((z * N + y) * N + x));  // x fastest
  }
  return b;
}
function camera(azimuthDeg) {
  const a = (azimuthDeg * Math.PI) / 180, c = (N - 1) / 2;
  return { position: [c + 120 * Math.sin(a), c, c + 120 * Math.cos(a)], focal_point: [c, c, c], view_up: [0, 1, 0] };
}
function upload(session_id, name, bytes, crc, chunk = 10000) {
  return new Promise((resolve, reject) => {
    const call = render.UploadVolume(meta(), (err, info) => (err ? reject(err) : resolve(info)));
    call.write({ header: { session_id, name, dims: [N, N, N], dtype: "DTYPE_UINT16", total_bytes: bytes.length,
      crc32c: crc } });
    for (let i = 0; i < bytes.length; i += chunk) call.write({ chunk: bytes.subarray(i, i + chunk) });
    call.end();
  });
}

await check("CRC-32C check value", () => {
  assert(crc32c(Buffer.from("123456789")) === 0xe3069283, "CRC-32C('123456789') = 0xE3069283");
});

await check("health Check and List", async () => {
  for (const service of ["", "cube3.v1.RenderService", "cube3.v1.AcquisitionService"]) {
    const r = await unary(health, "Check", { service }, "");
    assert(r.status === "SERVING", `${service || "(server)"} is ${r.status}`);
  }
  const list = await unary(health, "List", {}, "");
  assert(list.statuses["cube3.v1.RenderService"].status === "SERVING", "List names RenderService");
  return `${Object.keys(list.statuses).length} services`;
});

await check("reflection v1: services and commented descriptors", () => new Promise((resolve, reject) => {
  const call = reflection.ServerReflectionInfo(meta());
  const got = [];
  call.on("data", (r) => got.push(r));
  call.on("error", reject);
  call.on("end", () => {
    try {
      const names = got[0].list_services_response.service.map((s) => s.name);
      assert(names.includes("cube3.v1.RenderService") && names.includes("grpc.reflection.v1.ServerReflection"),
        `services: ${names}`);
      const files = got[1].file_descriptor_response.file_descriptor_proto;
      assert(files.some((f) => Buffer.from(f).includes("half-closes")), "the descriptors carry the protos' comments");
      resolve(`${names.length} services`);
    } catch (e) { reject(e); }
  });
  call.write({ list_services: "" });
  call.write({ file_containing_symbol: "cube3.v1.RenderService" });
  call.end();
}));

let describe;
await check("Describe", async () => {
  describe = await unary(render, "Describe", {});
  const modes = describe.modes.map((m) => m.name), presets = describe.presets.map((p) => p.name);
  assert(modes.includes("composite") && modes.includes("mip"), `modes ${modes}`);
  assert(presets.includes("mr-brain") && describe.max_image_side >= 512, `presets ${presets}`);
  return `${modes.length} modes, ${presets.length} presets, engine ${describe.engine}`;
});

const session = (await unary(render, "OpenSession", { client_name: "node conformance" })).session_id;
const bytes = ballBytes();

await check("chunked upload with CRC-32C", async () => {
  const info = await upload(session, "node-ball", bytes, crc32c(bytes));
  assert(info.dims.join() === `${N},${N},${N}` && info.dtype === "DTYPE_UINT16", JSON.stringify(info.dims));
  const listed = await unary(render, "ListDatasets", { session_id: session });
  assert(listed.datasets.some((d) => d.name === "node-ball"), "ListDatasets shows it");
});

await check("Render to PNG and JPEG, decoded", async () => {
  const params = { camera: camera(30), width: 64, height: 48, mode: "MODE_MIP", encoding: { format: "FORMAT_PNG" } };
  const png = await unary(render, "Render", { session_id: session, dataset: "node-ball", params });
  const img = decodePng(png.data);
  assert(img.width === 64 && img.height === 48, `PNG ${img.width}x${img.height}`);
  const center = img.data[(24 * 64 + 32) * img.channels], corner = img.data[0];
  assert(center > 150 && corner < 60, `PNG centre ${center}, corner ${corner}: the ball in the middle`);
  params.encoding = { format: "FORMAT_JPEG", quality: 90 };
  const jpg = await unary(render, "Render", { session_id: session, dataset: "node-ball", params });
  const dec = jpeg.decode(jpg.data, { useTArray: true });
  assert(dec.width === 64 && dec.height === 48, `JPEG ${dec.width}x${dec.height}`);
  const jc = dec.data[(24 * 64 + 32) * 4];
  assert(jc > 150 && dec.data[0] < 60, `JPEG centre ${jc}: the ball in the middle`);
  summary.frames += 2;
  return `PNG ${png.data.length} B, JPEG ${jpg.data.length} B`;
});

await check("StreamFrames: 20 updates, refusal on the stream, half-close ends with OK", () => new Promise((resolve, reject) => {
  const call = render.StreamFrames(meta());
  const sentAt = new Map(), latencies = [], refusals = [];
  let next = 1, frames = 0, lastFrame = null;
  const params = { camera: camera(0), width: 96, height: 96, mode: "MODE_COMPOSITE",
    encoding: { format: "FORMAT_JPEG", quality: 80 } };
  const send = () => {
    if (next === 11) {  // a NaN camera among them: refused, and the stream goes on
      call.write({ camera: { position: [NaN, 0, 100], focal_point: [0, 0, 0], view_up: [0, 1, 0] }, update_id: 1000 });
    }
    sentAt.set(next, performance.now());
    call.write({ camera: camera(18 * next), update_id: next });
    next += 1;
    if (next > 20) call.end();  // half-close: the server answers what it owes, then OK
  };
  call.on("data", (f) => {
    if (f.refused) { refusals.push(f.refused); return; }
    frames += 1; lastFrame = f;
    if (sentAt.has(f.update_id)) { latencies.push(performance.now() - sentAt.get(f.update_id)); sentAt.delete(f.update_id); }
    if (next <= 20 && f.update_id >= next - 1) send();  // steer: the next update once the last one shows
  });
  call.on("error", reject);
  call.on("status", (st) => {
    try {
      assert(st.code === grpc.status.OK, `ended with ${CODE[st.code]}: ${st.details}`);
      assert(lastFrame && lastFrame.update_id === 20 && !lastFrame.interactive, `last frame ${JSON.stringify(
        lastFrame && { u: lastFrame.update_id, i: lastFrame.interactive })}`);
      assert(refusals.length === 1 && refusals[0].update_id === 1000 && refusals[0].code === grpc.status.INVALID_ARGUMENT
        && refusals[0].message.includes("camera.position"), `refusals ${JSON.stringify(refusals)}`);
      latencies.sort((a, b) => a - b);
      summary.frames += frames;
      summary.stream = { frames, updates: 20, latency_ms_median: latencies[latencies.length >> 1],
        latency_ms_max: latencies[latencies.length - 1] };
      resolve(`${frames} frames, update -> frame ${summary.stream.latency_ms_median.toFixed(1)} ms median`);
    } catch (e) { reject(e); }
  });
  call.write({ start: { session_id: session, dataset: "node-ball", params, interaction: { scale: 0.5, still_ms: 50 } } });
  send();
}));

await check("Acquire: 5 steps as slabs, acknowledged", () => new Promise((resolve, reject) => {
  const call = acquisition.Acquire(meta());
  const acks = [];
  const nx = 16, ny = 16, nz = 16, slab = 4;
  call.on("data", (m) => {
    if (m.ready) {
      assert(m.ready.next_step === 0 && m.ready.dataset.dims.join() === "16,16,16", "AcquireReady describes the series");
      for (let step = 0; step < 5; step++) {
        const order = [2, 0, 3, 1];  // slabs in any order
        for (const k of order) {
          const data = Buffer.alloc(slab * ny * nx, 10 + 40 * step);
          call.write({ slab: { step, z0: k * slab, z1: (k + 1) * slab, data, crc32c: crc32c(data) } });
        }
      }
      call.end();
    } else acks.push(m.ack);
  });
  call.on("error", reject);
  call.on("status", (st) => {
    try {
      assert(st.code === grpc.status.OK, `ended with ${CODE[st.code]}: ${st.details}`);
      assert(acks.map((a) => a.step).join() === "0,1,2,3,4", `acks ${acks.map((a) => a.step)}`);
      resolve(`${acks.length} acks, record ${Math.max(...acks.map((a) => a.record_ms)).toFixed(1)} ms max`);
    } catch (e) { reject(e); }
  });
  call.write({ start: { session_id: session, dataset: "node-series", dims: [nx, ny, nz], dtype: "DTYPE_UINT8",
    scalar_min: 0, scalar_max: 255 } });
}));

function acquireOnce(start, slabs) {
  return new Promise((resolve, reject) => {
    const call = acquisition.Acquire(meta());
    call.on("data", (m) => { if (m.ready) { slabs.forEach((s) => call.write({ slab: s })); call.end(); } });
    call.on("error", reject);
    call.on("status", (st) => (st.code === grpc.status.OK ? resolve() : null));
    call.write({ start });
  });
}

await check("bad requests answer their status codes", async () => {
  const good = { camera: camera(0), width: 16, height: 16, encoding: { format: "FORMAT_PNG" } };
  const r = (params, dataset = "node-ball", session_id = session) =>
    unary(render, "Render", { session_id, dataset, params });
  const out = [];
  out.push(await refused("NaN camera", "INVALID_ARGUMENT", r({ ...good, camera: { ...good.camera, position: [NaN, 0, 1] } })));
  out.push(await refused("width 0", "INVALID_ARGUMENT", r({ ...good, width: 0 })));
  out.push(await refused("width above max_image_side", "INVALID_ARGUMENT", r({ ...good, width: describe.max_image_side + 1 })));
  out.push(await refused("unknown preset", "INVALID_ARGUMENT", r({ ...good, transfer_function: { preset: "nope" } })));
  out.push(await refused("unknown dataset", "NOT_FOUND", r(good, "no-such-dataset")));
  out.push(await refused("unknown session", "NOT_FOUND", r(good, "node-ball", "no-such-session")));
  out.push(await refused("upload with a wrong CRC-32C", "INVALID_ARGUMENT", upload(session, "node-bad-crc", bytes, crc32c(bytes) ^ 1)));
  out.push(await refused("the bad upload kept nothing", "NOT_FOUND",
    unary(render, "GetDataset", { session_id: session, name: "node-bad-crc" })));
  out.push(await refused("upload with a taken name", "ALREADY_EXISTS", upload(session, "node-ball", bytes, crc32c(bytes))));
  const start = { session_id: session, dataset: "node-series", dims: [16, 16, 16], dtype: "DTYPE_UINT8" };
  out.push(await refused("Acquire to an existing series without append", "ALREADY_EXISTS", acquireOnce(start, [])));
  const data = Buffer.alloc(16 * 16 * 16, 7);
  out.push(await refused("Acquire step out of sequence", "INVALID_ARGUMENT",
    acquireOnce({ ...start, append: true }, [{ step: 9, z0: 0, z1: 16, data }])));
  if (TOKEN) out.push(await refused("no bearer token", "UNAUTHENTICATED", unary(render, "Describe", {}, "")));
  return `${out.length} refusals`;
});

await check("ownership across two sessions and two principals", async () => {
  const OTHER = args["other-token"], VIEWER = args["viewer-token"];
  const other = (await unary(render, "OpenSession", { client_name: "node other" }, OTHER || TOKEN)).session_id;
  const info = await upload(session, "node-private", bytes, crc32c(bytes));
  assert(info.private, "an upload without publish is private");
  const listed = await unary(render, "ListDatasets", { session_id: other }, OTHER || TOKEN);
  assert(!listed.datasets.some((d) => d.name === "node-private"), "another session does not list it");
  const hidden = await refused("another session's private dataset", "NOT_FOUND",
    unary(render, "GetDataset", { session_id: other, name: "node-private" }, OTHER || TOKEN));
  assert((hidden.match(/node-private/g) || []).length === 1, `the refusal names it only as asked: ${hidden}`);
  const published = await unary(render, "PublishDataset", { session_id: session, name: "node-private" });
  assert(!published.private, "published");
  await unary(render, "GetDataset", { session_id: other, name: "node-private" }, OTHER || TOKEN);
  if (OTHER) {
    await refused("deleting another principal's dataset", "PERMISSION_DENIED",
      unary(render, "DeleteDataset", { session_id: other, name: "node-private" }, OTHER));
  }
  await unary(render, "DeleteDataset", { session_id: session, name: "node-private" });
  await refused("a deleted dataset", "NOT_FOUND", unary(render, "GetDataset", { session_id: session, name: "node-private" }));
  await refused("deleting the built-in dataset", "PERMISSION_DENIED",
    unary(render, "DeleteDataset", { session_id: session, name: "shell" }));
  if (VIEWER) {
    const vs = (await unary(render, "OpenSession", { client_name: "node viewer" }, VIEWER)).session_id;
    await unary(render, "ListDatasets", { session_id: vs }, VIEWER);
    await refused("a viewer uploading", "PERMISSION_DENIED", new Promise((resolve, reject) => {
      const call = render.UploadVolume(meta(VIEWER), (err, r) => (err ? reject(err) : resolve(r)));
      call.write({ header: { session_id: vs, name: "node-viewer-upload", dims: [1, 1, 1], dtype: "DTYPE_UINT8",
        total_bytes: 1, crc32c: crc32c(Buffer.from([0])) } });
      call.write({ chunk: Buffer.from([0]) });
      call.end();
    }));
  }
  return OTHER && VIEWER ? "two producers and a viewer" : "two sessions of one principal";
});

await unary(render, "CloseSession", { session_id: session }).catch(() => {});
summary.ok = summary.failed === 0;
console.log(JSON.stringify(summary));
for (const c of [render, acquisition, health, reflection]) c.close();
process.exit(summary.failed ? 1 : 0);
