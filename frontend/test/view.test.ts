import assert from "node:assert/strict";
import { describe, test } from "node:test";

import { formatLength, formatPoint, scaleBar, View } from "../src/view";

function close(a: number, b: number, eps = 1e-9): void {
  assert.ok(Math.abs(a - b) < eps, `${a} is not ${b}`);
}

describe("View", () => {
  test("world y goes up, screen y goes down, and the two transforms invert each other", () => {
    const view = new View();
    view.resize(800, 600);
    view.scale = 100;
    view.centreOn({ x: 1, y: 2 });
    const centre = view.toScreen({ x: 1, y: 2 });
    close(centre.x, 400);
    close(centre.y, 300);
    const above = view.toScreen({ x: 1, y: 2.5 });
    close(above.y, 250);
    for (const p of [
      { x: 0, y: 0 },
      { x: -3.2, y: 7.7 },
    ]) {
      const back = view.toWorld(view.toScreen(p));
      close(back.x, p.x);
      close(back.y, p.y);
    }
  });

  test("zooming keeps the point under the cursor in place", () => {
    const view = new View();
    view.resize(800, 600);
    const anchor = { x: 123, y: 456 };
    const before = view.toWorld(anchor);
    view.zoomAt(anchor, 2.5);
    const after = view.toWorld(anchor);
    close(after.x, before.x);
    close(after.y, before.y);
    assert.equal(view.userMoved, true);
  });

  test("zoom stays within bounds", () => {
    const view = new View();
    view.zoomAt({ x: 0, y: 0 }, 1e9);
    assert.equal(view.scale, 20_000);
    view.zoomAt({ x: 0, y: 0 }, 1e-12);
    assert.equal(view.scale, 5);
  });

  test("fit shows the whole rectangle, centred, with the margin", () => {
    const view = new View();
    view.resize(1000, 500);
    view.panBy(10, 10);
    view.fit({ minX: 0, minY: 0, maxX: 4, maxY: 2 }, 50);
    close(view.scale, 200); // height limits: (500 - 100) / 2
    const lowerLeft = view.toScreen({ x: 0, y: 0 });
    const upperRight = view.toScreen({ x: 4, y: 2 });
    close(lowerLeft.y, 450);
    close(upperRight.y, 50);
    close((lowerLeft.x + upperRight.x) / 2, 500);
    assert.equal(view.userMoved, false);
    const visible = view.visibleBounds();
    assert.ok(visible.minX <= 0 && visible.maxX >= 4 && visible.minY <= 0 && visible.maxY >= 2);
  });

  test("panning moves the picture by the pixels dragged", () => {
    const view = new View();
    view.resize(400, 400);
    const before = view.toScreen({ x: 0.3, y: 0.4 });
    view.panBy(15, -20);
    const after = view.toScreen({ x: 0.3, y: 0.4 });
    close(after.x - before.x, 15);
    close(after.y - before.y, -20);
  });
});

describe("scale bar", () => {
  test("picks a 1-2-5 length that fits", () => {
    assert.deepEqual(scaleBar(100, 120), { metres: 1, pixels: 100, label: "1 m" });
    assert.equal(scaleBar(500, 120).label, "20 cm");
    assert.equal(scaleBar(250, 140).label, "50 cm");
    assert.equal(scaleBar(20_000, 120).label, "5 mm");
    assert.equal(scaleBar(10, 120).label, "10 m");
    for (const scale of [7, 33, 123, 999, 4321]) {
      const bar = scaleBar(scale, 120);
      assert.ok(bar.pixels <= 120 && bar.pixels > 120 / 2.5 - 1e-9, `${scale}: ${bar.pixels}`);
    }
  });

  test("lengths and points read well", () => {
    assert.equal(formatLength(0.005), "5 mm");
    assert.equal(formatLength(0.02), "2 cm");
    assert.equal(formatLength(2), "2 m");
    assert.equal(formatPoint({ x: 1.23456, y: -0.5 }), "x 1.235 m, y -0.500 m");
  });
});
