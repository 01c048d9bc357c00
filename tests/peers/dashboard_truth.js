// Opens the AirSwarm dashboard in headless Chromium (Debian's, through playwright-core) while
// each drone flies on poses that are not its truth, and reads what the page shows: the table's
// distance from each pose to its truth, and in the plan view where the truth's ring and the
// pose's dot were drawn (the page's own record of its marks) and whether the pixels there are
// inked in the drone's colour. Prints one JSON line of what it saw; exits 1 on failure.
//
//   node dashboard_truth.js URL DRONES
"use strict";

const { launch, open, until } = require("./chromium");

const [url, dronesArg] = process.argv.slice(2);
const drones = Number(dronesArg);

(async () => {
  const browser = await launch();
  const seen = {};
  try {
    const { page, errors } = await open(browser, url);
    // Each row's position reads "x, y, z (truth x, y, z, N cm off)".
    seen.positions = await until("every row showing its truth", 20, async () => {
      const t = await page.locator("#drones tbody td.position").allTextContents();
      return t.length === drones && t.every((p) => /cm off/.test(p)) ? t : null;
    });
    seen.off_cm = seen.positions.map((p) => Number(/([\d.]+) cm off/.exec(p)[1]));
    // The plan view's marks of the last frame, and its pixels.
    const look = await page.evaluate(() => {
      const top = window.__airswarm.marks().plan;
      const canvas = document.getElementById("plan");
      const img = canvas.getContext("2d").getImageData(0, 0, canvas.width, canvas.height);
      const rgb = (x, y) => {
        const i = 4 * (Math.round(y) * img.width + Math.round(x));
        return img.data[i + 3] === 0 ? [255, 255, 255] : [img.data[i], img.data[i + 1], img.data[i + 2]];
      };
      const hex = (c) => [1, 3, 5].map((k) => parseInt(c.slice(k, k + 2), 16));
      // A pixel is the mark's when nearer its colour than the white page.
      const inked = (p, c) => {
        const d = (a, b) => Math.hypot(a[0] - b[0], a[1] - b[1], a[2] - b[2]);
        return d(p, c) < d(p, [255, 255, 255]);
      };
      return top.marks.map((m) => {
        const c = hex(m.colour);
        let on = 0;
        for (let k = 0; k < 32; k++) {
          const a = (2 * Math.PI * k) / 32;
          if (inked(rgb(m.x + m.r * Math.cos(a), m.y + m.r * Math.sin(a)), c)) on++;
        }
        return { ...m, px_per_m: top.px_per_m, edge_inked: on / 32, centre_inked: inked(rgb(m.x, m.y), c) };
      });
    });
    seen.marks = look;
    const ids = [...new Set(look.map((m) => m.id))].sort();
    if (ids.length !== drones) throw new Error("marks for " + ids.length + " drones: " + JSON.stringify(look));
    seen.drawn_apart_m = [];
    seen.ring_inked = [];
    seen.ring_hollow = [];
    seen.dot_filled = [];
    for (const id of ids) {
      const ring = look.find((m) => m.id === id && m.kind === "truth");
      const dot = look.find((m) => m.id === id && m.kind === "pose");
      if (!ring || !dot) throw new Error(id + " lacks a ring or a dot: " + JSON.stringify(look));
      seen.drawn_apart_m.push(Math.hypot(ring.x - dot.x, ring.y - dot.y) / ring.px_per_m);
      seen.ring_inked.push(ring.edge_inked);
      seen.ring_hollow.push(!ring.centre_inked);
      seen.dot_filled.push(dot.centre_inked);
    }
    if (errors.length) throw new Error("page errors: " + errors.join("; "));
    seen.ok = true;
  } catch (e) {
    seen.ok = false;
    seen.error = String(e && e.stack ? e.stack : e);
  } finally {
    await browser.close();
  }
  console.log(JSON.stringify(seen));
  process.exit(seen.ok ? 0 : 1);
})();
