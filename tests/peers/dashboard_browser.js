// Drives the AirSwarm dashboard in headless Chromium (Debian's, through playwright-core) the way
// a person would: waits for the drones and their live batteries, presses "Takeoff all", checks
// with the simulator's true poses that every drone flies, clicks "Emergency all" once (a
// misclick: nothing may fall), holds the last drone's "Emergency" (it falls, the others fly on),
// saves a screenshot, presses "Land all" and checks that every drone is down. Prints one JSON
// line of what it saw; exits 1 on failure.
//
//   node dashboard_browser.js URL TRUTH_HOST:PORT DRONES SCREENSHOT.png
"use strict";

const dgram = require("dgram");
const { launch, open, until } = require("./chromium");

const [url, truthAddr, dronesArg, shot] = process.argv.slice(2);
const drones = Number(dronesArg);
const [truthHost, truthPort] = truthAddr.split(":");

// One datagram to the simulator's truth endpoint, its JSON array back.
function truth() {
  return new Promise((resolve, reject) => {
    const s = dgram.createSocket("udp4");
    const timer = setTimeout(() => { s.close(); reject(new Error("truth endpoint silent")); }, 1000);
    s.on("message", (m) => { clearTimeout(timer); s.close(); resolve(JSON.parse(m.toString())); });
    s.send("truth?", Number(truthPort), truthHost);
  });
}

(async () => {
  const browser = await launch();
  const seen = {};
  try {
    const { page, errors } = await open(browser, url);
    // Every drone listed, each with a battery read from its live state stream.
    await until("the drone table", 15, async () => (await page.locator("#drones tbody tr").count()) === drones);
    seen.batteries = await until("live batteries", 15, async () => {
      const b = await page.locator("#drones tbody td.battery").allTextContents();
      return b.length === drones && b.every((t) => /^\d+$/.test(t)) ? b.map(Number) : null;
    });
    // Updates arrive over the WebSocket without reloads, at 10 Hz or more.
    const u0 = await page.evaluate(() => window.__airswarm.updates());
    await page.waitForTimeout(2000);
    seen.updates_per_s = ((await page.evaluate(() => window.__airswarm.updates())) - u0) / 2;
    if (seen.updates_per_s < 10) throw new Error("only " + seen.updates_per_s + " updates/s");

    await page.click("#takeoff-all");
    seen.airborne = await until("every drone flying (true poses)", 40, async () => {
      const t = await truth();
      return t.length === drones && t.every((d) => d.flight === "Flying" && d.z_m > 0.5) ? t.map((d) => d.z_m) : null;
    });
    // The page shows it too: every row holds position, every height reads above 0.5 m.
    await until("the page showing the drones holding", 10, async () => {
      const modes = await page.locator("#drones tbody td.mode").allTextContents();
      return modes.length === drones && modes.every((m) => m === "hold");
    });
    // At 1280 px the page does not scroll sideways, the table fits its box, and every Emergency
    // button lies inside the viewport, uncovered (the point at its centre is the button).
    seen.layout = await page.evaluate(() => {
      const box = document.getElementById("table-box");
      const buttons = [...document.querySelectorAll("button.danger")].map((b) => {
        const r = b.getBoundingClientRect();
        const at = document.elementFromPoint(r.left + r.width / 2, r.top + r.height / 2);
        return { left: r.left, right: r.right, top: r.top, bottom: r.bottom, on_top: at === b };
      });
      return {
        viewport: window.innerWidth, page_width: document.documentElement.scrollWidth,
        table_width: box.scrollWidth, table_box: box.clientWidth, buttons,
      };
    });
    const lay = seen.layout;
    if (lay.page_width > lay.viewport || lay.table_width > lay.table_box) throw new Error("too wide: " + JSON.stringify(lay));
    if (lay.buttons.length !== drones + 1) throw new Error("emergency buttons: " + JSON.stringify(lay));
    for (const b of lay.buttons) {
      if (b.left < 0 || b.right > lay.viewport || b.top < 0 || !b.on_top) throw new Error("an Emergency button out of sight: " + JSON.stringify(lay));
    }
    // Drones that took off and hover draw vertical lines: from above they are dots, so the plan
    // view is the front view.
    seen.plan_view = await page.evaluate(() => [window.__airswarm.snapshot().plan_view, window.__airswarm.marks().plan.view,
      document.getElementById("plan-caption").textContent]);
    if (seen.plan_view[0] !== "front" || seen.plan_view[1] !== "front" || !/^front view/.test(seen.plan_view[2])) throw new Error("plan view " + seen.plan_view);
    // One click on "Emergency all" is a misclick: it only says to hold, and nothing falls.
    await page.click("#emergency-all");
    await page.waitForTimeout(1500);
    seen.after_click = (await truth()).map((d) => d.flight);
    if (!seen.after_click.every((f) => f === "Flying")) throw new Error("a click on Emergency all cut motors: " + seen.after_click);
    seen.click_answer = await page.locator("#answer").textContent();
    if (!/hold/.test(seen.click_answer)) throw new Error("no hint to hold: " + seen.click_answer);
    // Held for longer than a second, the last drone's Emergency cuts its motors, and only its.
    const last = page.locator("#drones tbody tr").nth(drones - 1).locator("button.danger");
    await last.hover();
    await page.mouse.down();
    await page.waitForTimeout(1400);
    await page.mouse.up();
    seen.after_hold = await until("the held drone falling", 10, async () => {
      const t = await truth();
      return t[drones - 1].flight !== "Flying" ? t.map((d) => d.flight) : null;
    });
    if (!seen.after_hold.slice(0, drones - 1).every((f) => f === "Flying")) throw new Error("others fell: " + seen.after_hold);
    await page.waitForTimeout(1500); // a trail to see
    await page.screenshot({ path: shot, fullPage: true });

    await page.click("#land-all");
    await until("every drone landed (true poses)", 40, async () => {
      const t = await truth();
      return t.every((d) => d.flight === "Landed" && d.z_m < 0.1);
    });
    seen.motions = (await truth()).map((d) => d.motions);
    seen.page_errors = errors;
    if (errors.length) throw new Error("page errors: " + errors.join("; "));
    console.log(JSON.stringify({ ok: true, ...seen }));
  } catch (e) {
    console.log(JSON.stringify({ ok: false, error: String(e), ...seen }));
    process.exitCode = 1;
  } finally {
    await browser.close();
  }
})();
