// Screenshot of the Foxglove live view (see setup.sh for the whole recipe).
// usage: NODE_PATH=<setup dir>/node/node_modules node shot.js <url> [out.png] [waitMs]
const { chromium } = require("playwright-core");
const [url, out = "foxglove_live_view.png", waitMs = "30000"] = process.argv.slice(2);
if (!url) { console.error("usage: node shot.js <url> [out.png] [waitMs]"); process.exit(2); }
(async () => {
  const browser = await chromium.launch({
    executablePath: process.env.CHROMIUM || "/usr/bin/chromium",
    headless: true,
    args: ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
      "--ignore-gpu-blocklist", "--disable-background-networking", "--disable-component-update"],
  });
  const page = await browser.newPage({ viewport: { width: 1600, height: 900 } });
  // offline: only the local page and the local bridge
  await page.route("**/*", (r) => (/^(https?|wss?):\/\/(127\.0\.0\.1|localhost)[:/]/.test(r.request().url())
    || !/^(https?|wss?):/.test(r.request().url()) ? r.continue() : r.abort()));
  page.on("pageerror", (e) => console.log("[pageerror]", String(e).slice(0, 300)));
  await page.goto(url, { waitUntil: "load", timeout: 120000 });
  await page.mouse.move(1590, 890); // keep hover tooltips out of the picture
  await page.waitForTimeout(Number(waitMs));
  await page.screenshot({ path: out });
  console.log("wrote", out);
  await browser.close();
})().catch((e) => { console.error(e); process.exit(1); });
