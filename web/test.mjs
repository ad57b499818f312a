// Load the page in headless Chromium and check what it draws: node test.mjs URL (of
// index.html; loaded with ?copy, as that Chromium cannot present a WebGPU canvas).
// Needs /usr/bin/chromium (Debian's; MEMOCC_CHROMIUM names another) and playwright-core
// (web/package.json). Chromium's WebGPU runs there on its bundled SwiftShader (a CPU
// adapter, offered only with --enable-unsafe-webgpu); web/README.md says why not lavapipe.
// Writes the canvas to $MEMOCC_WEB_SHOT (default /tmp/web-page.png).
import { chromium } from "playwright-core";

const url = process.argv[2];
const frames = 90; // FRAMES in src/lib.rs: the whole walk
const shot = process.env.MEMOCC_WEB_SHOT ?? "/tmp/web-page.png";
// sRGB bytes of the room's classes 1..=5 (memocc_core::class_colour), and every
// brightness a voxel face gets (render::FACE_SHADE, times OUTLINE_SHADE at its edges).
const classes = { floor: [152, 118, 84], walls: [174, 174, 174], table: [191, 176, 67], cabinet: [55, 211, 242], box: [191, 19, 112] };
const shades = [0.7, 0.8, 0.62, 0.9, 0.45, 1.0].flatMap((s) => [s, 0.7 * s]);
// Shares of the canvas, about half what the whole walk's map covers from the overview
// (floor 5.7 %, walls 17 %, table 1.9 %, cabinet 1.3 %); the box hides behind the table.
const least = { floor: 0.03, walls: 0.08, table: 0.01, cabinet: 0.007 };

const browser = await chromium.launch({
  executablePath: process.env.MEMOCC_CHROMIUM ?? "/usr/bin/chromium",
  args: ["--enable-unsafe-webgpu", "--no-sandbox", "--no-first-run", "--disable-background-networking", "--disable-component-update", "--disable-sync"],
});
let failed = false;
const check = (ok, what) => {
  console.log(`${ok ? "ok" : "FAILED"}: ${what}`);
  failed ||= !ok;
};
try {
  const page = await browser.newPage({ viewport: { width: 800, height: 700 } });
  page.on("console", (m) => console.log(`page console (${m.type()}): ${m.text()}`));
  page.on("pageerror", (e) => console.log(`page error: ${e}`));
  const begun = Date.now();
  await page.goto(`${url}?copy`);
  // Until the canvas shows the map of the whole walk (the GPU may lag the page).
  await page.waitForFunction((n) => window.memoccError || window.memoccDrawn >= n, frames, { timeout: 300_000, polling: 100 }).catch((e) => console.log(`${e}`));
  const seconds = (Date.now() - begun) / 1000;
  const state = await page.evaluate(async () => {
    const info = (await navigator.gpu.requestAdapter())?.info ?? {};
    return { error: window.memoccError, frames: window.memoccFrames, drawn: window.memoccDrawn, adapter: `${info.vendor} ${info.architecture} ${info.description}` };
  });
  console.log(`adapter: ${state.adapter}; ${state.frames} frames mapped, the map of ${state.drawn} on the canvas after ${seconds.toFixed(1)} s`);
  check(!state.error && state.drawn >= frames, `the page maps all ${frames} frames and draws them${state.error ? ` (${state.error})` : ""}`);
  const png = await page.locator("#map").screenshot({ path: shot, style: "#map { border: none !important }" });
  console.log(`canvas: ${shot}`);
  // Decoded by the page's own PNG decoder, counted in Node.
  const { width, height, data } = await page.evaluate(async (b64) => {
    const image = new Image();
    image.src = `data:image/png;base64,${b64}`;
    await image.decode();
    const c = Object.assign(document.createElement("canvas"), { width: image.width, height: image.height });
    const g = c.getContext("2d");
    g.drawImage(image, 0, 0);
    return { width: c.width, height: c.height, data: Array.from(g.getImageData(0, 0, c.width, c.height).data) };
  }, png.toString("base64"));
  const near = (p, c) => shades.some((s) => [0, 1, 2].every((i) => Math.abs(p[i] - c[i] * s) <= 2));
  const counts = Object.fromEntries(["white", ...Object.keys(classes), "other"].map((k) => [k, 0]));
  for (let i = 0; i < data.length; i += 4) {
    const p = data.slice(i, i + 3);
    const name = p.every((v) => v === 255) ? "white" : Object.keys(classes).find((k) => near(p, classes[k])) ?? "other";
    counts[name] += 1;
  }
  const pixels = width * height;
  console.log(`${width} x ${height} pixels: ${Object.entries(counts).map(([k, n]) => `${k} ${(100 * n / pixels).toFixed(1)} %`).join(", ")}`);
  for (const [name, share] of Object.entries(least)) {
    check(counts[name] >= share * pixels, `${name} voxels cover at least ${(100 * share).toFixed(1)} % of the canvas`);
  }
  // Voxels are flat-shaded cubes: every other pixel is a class colour.
  check(counts.other <= 0.001 * pixels, `no pixel has a colour that is neither the background nor a class's (${counts.other} have)`);
} finally {
  await browser.close();
}
process.exit(failed ? 1 : 0);
