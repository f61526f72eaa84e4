// Loads the operator's view in headless chromium as a person would: waits for the picture
// and the numbers, checks that the picture changes over time, that every number on the page
// is the one /metrics gave, and that the banners are exactly the faults in force; then saves
// a screenshot. Usage: node view.mjs URL SCREENSHOT.png
import { chromium } from "playwright-core";

const [url, screenshot] = process.argv.slice(2);
const fail = (msg) => { console.error("view.mjs: FAIL: " + msg); process.exit(1); };

const browser = await chromium.launch({
  executablePath: "/usr/bin/chromium",
  args: ["--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync"],
});
try {
  const page = await browser.newPage({ viewport: { width: 1400, height: 900 } });
  page.setDefaultTimeout(20000);
  // Every /metrics answer the page received, as the network delivered it.
  const answers = [];
  page.on("response", async (r) => {
    if (new URL(r.url()).pathname === "/metrics") answers.push(await r.text());
  });
  const outside = [];
  page.on("request", (r) => { if (!r.url().startsWith(new URL(url).origin)) outside.push(r.url()); });
  await page.goto(url);

  await page.waitForFunction(() => {
    const img = document.getElementById("stream");
    const results = document.querySelector('td[data-metric="honeycombd_results_total"]');
    return img.complete && img.naturalWidth > 0 && results.textContent !== "" && results.textContent !== "–";
  });

  // The picture as the screen shows it: the stream's element, captured a few times.
  const sums = [];
  const stream = page.locator("#stream");
  const size = await stream.evaluate((img) => ({ w: img.naturalWidth, height: img.naturalHeight }));
  for (let i = 0; i < 6; i++) {
    const png = await stream.screenshot();
    let h = 0;
    for (const b of png) h = (h * 31 + b) >>> 0;
    sums.push({ h, ...size });
    await page.waitForTimeout(400);
  }
  const distinct = new Set(sums.map((s) => s.h)).size;
  console.log(`view.mjs: picture ${sums[0].w}x${sums[0].height}, ${distinct} distinct of ${sums.length} samples 0.4 s apart`);
  if (distinct < 2) fail("the picture does not change over time");

  // The numbers: what the page shows against the last /metrics answers it got.
  const parse = (text) => {
    const out = [];
    for (const line of text.split("\n")) {
      const m = line.match(/^([a-zA-Z_:][a-zA-Z0-9_:]*)(?:\{(.*)\})? (\S+)$/);
      if (!m) continue;
      const labels = Object.fromEntries([...(m[2] || "").matchAll(/(\w+)="([^"]*)"/g)].map((l) => [l[1], l[2]]));
      out.push({ name: m[1], labels, value: Number(m[3]) });
    }
    return out;
  };
  const shown = await page.evaluate(() => ({
    metrics: [...document.querySelectorAll("td[data-metric]")].map((td) => ({
      name: td.dataset.metric, text: td.textContent,
      scale: Number(td.dataset.scale || 1), digits: Number(td.dataset.digits || 0) })),
    labels: [...document.querySelectorAll("td[data-label]")].map((td) => ({
      name: td.dataset.label, key: td.dataset.key, text: td.textContent })),
    banners: [...document.querySelectorAll("#banners div")].map((d) => d.textContent),
  }));
  const matches = (text) => {
    const samples = parse(text);
    for (const m of shown.metrics) {
      const s = samples.find((s) => s.name === m.name && Object.keys(s.labels).length === 0);
      const want = s ? (s.value * m.scale).toFixed(m.digits) : "–";
      if (m.text !== want) return `${m.name}: page shows ${m.text}, /metrics says ${want}`;
    }
    for (const l of shown.labels) {
      const s = samples.find((s) => s.name === l.name && s.value === 1);
      const want = s ? s.labels[l.key] : "–";
      if (l.text !== want) return `${l.name}: page shows ${l.text}, /metrics says ${want}`;
    }
    const faults = samples.filter((s) => s.name === "honeycombd_fault").map((s) => s.labels.reason);
    if (JSON.stringify(faults) !== JSON.stringify(shown.banners)) {
      return `banners ${JSON.stringify(shown.banners)}, faults ${JSON.stringify(faults)}`;
    }
    return null;
  };
  // The page may have received one more answer than it had drawn when it was read.
  const last = answers.slice(-2).map(matches);
  if (!last.includes(null)) fail(last.join("; "));
  const filled = shown.metrics.filter((m) => m.text !== "–").map((m) => m.name);
  for (const need of ["honeycombd_results_total", "honeycombd_nodes", "honeycombd_capture_to_sink_p99_seconds",
    "honeycombd_input_frames_per_second", "honeycombd_link_delivered_total"]) {
    if (!filled.includes(need)) fail(`${need} is not on the page`);
  }
  // And a fresh /metrics from outside the page goes on from what the page shows.
  const fresh = parse(await (await fetch(new URL("metrics", url))).text());
  const results = (samples) => samples.find((s) => s.name === "honeycombd_results_total").value;
  const onPage = Number(shown.metrics.find((m) => m.name === "honeycombd_results_total").text);
  if (!(results(fresh) >= onPage)) fail(`results went back: page ${onPage}, now ${results(fresh)}`);
  console.log(`view.mjs: ${filled.length} numbers on the page match /metrics (${answers.length} answers seen); banners ${JSON.stringify(shown.banners)}`);
  if (outside.length) fail("the page loaded from elsewhere: " + outside.join(" "));

  await page.screenshot({ path: screenshot });
  console.log(`view.mjs: screenshot ${screenshot}`);
} finally {
  await browser.close();
}
