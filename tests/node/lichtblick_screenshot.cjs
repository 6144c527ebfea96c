// Serves a Lichtblick web build and one recording (HTTP range requests), opens it headless in
// Chromium with a layout (injected as the Lichtblick Docker image does: the index.html
// placeholder of LICHTBLICK_SUITE_DEFAULT_LAYOUT) and saves a screenshot (docs/foxglove.md):
//   NODE_PATH=.../node_modules node lichtblick_screenshot.cjs BUILD_DIR RUN.mcap \
//       docs/foxglove-layout.json OUT.png [RFC3339 TIME]
// Needs playwright-core and Debian's chromium (/usr/bin/chromium). Not run by the tests: no
// Lichtblick build was made here (docs/foxglove.md says what was tried).
"use strict";
const http = require("node:http");
const fs = require("node:fs");
const path = require("node:path");
const { chromium } = require("playwright-core");

const [buildDir, recording, layoutFile, out, seekArg] = process.argv.slice(2);
const layout = fs.readFileSync(layoutFile, "utf8");
const types = { ".html": "text/html", ".js": "text/javascript", ".css": "text/css", ".wasm": "application/wasm",
  ".json": "application/json", ".svg": "image/svg+xml", ".png": "image/png", ".woff2": "font/woff2", ".ttf": "font/ttf" };

function serveFile(req, res, file) {
  const stat = fs.statSync(file);
  const headers = { "Access-Control-Allow-Origin": "*", "Accept-Ranges": "bytes",
    "Content-Type": types[path.extname(file)] || "application/octet-stream",
    "Access-Control-Expose-Headers": "Content-Length, Content-Range, Accept-Ranges" };
  const range = req.headers.range;
  if (range) {
    const m = /bytes=(\d*)-(\d*)/.exec(range);
    let start = m[1] ? Number(m[1]) : stat.size - Number(m[2]);
    let end = m[1] && m[2] ? Number(m[2]) : stat.size - 1;
    end = Math.min(end, stat.size - 1);
    res.writeHead(206, { ...headers, "Content-Range": `bytes ${start}-${end}/${stat.size}`, "Content-Length": end - start + 1 });
    if (req.method === "HEAD") return res.end();
    fs.createReadStream(file, { start, end }).pipe(res);
    return;
  }
  res.writeHead(200, { ...headers, "Content-Length": stat.size });
  if (req.method === "HEAD") return res.end();
  fs.createReadStream(file).pipe(res);
}

const server = http.createServer((req, res) => {
  const url = new URL(req.url, "http://x");
  if (req.method === "OPTIONS") {
    res.writeHead(204, { "Access-Control-Allow-Origin": "*", "Access-Control-Allow-Headers": "*", "Access-Control-Allow-Methods": "GET, HEAD" });
    return res.end();
  }
  if (url.pathname === "/run.mcap") return serveFile(req, res, recording);
  let file = path.join(buildDir, decodeURIComponent(url.pathname));
  if (!file.startsWith(buildDir) || !fs.existsSync(file) || fs.statSync(file).isDirectory()) file = path.join(buildDir, "index.html");
  if (file.endsWith("index.html")) {
    const html = fs.readFileSync(file, "utf8").replace("/*LICHTBLICK_SUITE_DEFAULT_LAYOUT_PLACEHOLDER*/", layout);
    res.writeHead(200, { "Content-Type": "text/html" });
    return res.end(html);
  }
  serveFile(req, res, file);
});

server.listen(0, "127.0.0.1", async () => {
  const port = server.address().port;
  const base = `http://127.0.0.1:${port}`;
  const browser = await chromium.launch({ executablePath: "/usr/bin/chromium",
    args: ["--no-sandbox", "--use-gl=swiftshader", "--enable-unsafe-swiftshader", "--ignore-gpu-blocklist"] });
  const page = await browser.newPage({ viewport: { width: 1600, height: 900 } });
  page.on("console", (m) => { if (m.type() === "error") console.error("console:", m.text().slice(0, 300)); });
  const url = `${base}/?ds=remote-file&ds.url=${encodeURIComponent(base + "/run.mcap")}` +
    (seekArg ? `&time=${encodeURIComponent(seekArg)}` : "");
  console.error("open", url);
  await page.goto(url, { waitUntil: "load", timeout: 120000 });
  await page.waitForTimeout(Number(process.env.SHOT_WAIT_MS || 30000));
  await page.screenshot({ path: out });
  console.error("saved", out);
  await browser.close();
  server.close();
});
