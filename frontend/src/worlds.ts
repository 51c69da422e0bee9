/**
 * World choice: the gallery of bundled and uploaded worlds (thumbnails from the server), and the
 * upload form — file picker or drag and drop, resolution, and the start pose set on the preview
 * (click = position, drag = heading). Server errors are shown in words next to the form.
 */

import { Api, ApiError, type World } from "./api";

export interface WorldsUi {
  gallery: HTMLElement;
  fileInput: HTMLInputElement;
  dropZone: HTMLElement;
  dropText: HTMLElement;
  previewWrap: HTMLElement;
  preview: HTMLCanvasElement;
  startHint: HTMLElement;
  resolution: HTMLInputElement;
  name: HTMLInputElement;
  submit: HTMLButtonElement;
  clearStart: HTMLButtonElement;
  form: HTMLFormElement;
  error: HTMLElement;
}

/** A preview pixel (CSS px on a canvas showing the image scaled by `scale`) → world metres. */
export function previewToWorld(
  px: number,
  py: number,
  scale: number,
  imageHeightPx: number,
  resolutionM: number,
): { x: number; y: number } {
  const col = px / scale;
  const row = py / scale;
  return { x: col * resolutionM, y: (imageHeightPx - row) * resolutionM };
}

/** The heading (radians, counter-clockwise from +x, world y up) of a drag on the screen. */
export function dragHeading(dx: number, dy: number): number {
  return Math.atan2(-dy, dx);
}

export function describeWorld(world: World): string {
  const w = world.width_px * world.resolution_m;
  const h = world.height_px * world.resolution_m;
  return `${w.toFixed(2)} × ${h.toFixed(2)} m`;
}

export class WorldPicker {
  worlds: World[] = [];
  selected: World | null = null;
  onSelect: (world: World) => void = () => undefined;
  private file: File | null = null;
  private image: HTMLImageElement | null = null;
  private previewScale = 1;
  private start: { x: number; y: number; theta: number; px: number; py: number } | null = null;

  constructor(
    private readonly api: Api,
    private readonly ui: WorldsUi,
  ) {
    ui.fileInput.addEventListener("change", () => {
      const file = ui.fileInput.files?.[0];
      if (file) void this.choose(file);
    });
    for (const type of ["dragenter", "dragover"]) {
      ui.dropZone.addEventListener(type, (event) => {
        event.preventDefault();
        ui.dropZone.classList.add("dragging");
      });
    }
    for (const type of ["dragleave", "drop"]) {
      ui.dropZone.addEventListener(type, () => ui.dropZone.classList.remove("dragging"));
    }
    ui.dropZone.addEventListener("drop", (event) => {
      event.preventDefault();
      const file = (event as DragEvent).dataTransfer?.files[0];
      if (file) void this.choose(file);
    });
    ui.form.addEventListener("submit", (event) => {
      event.preventDefault();
      void this.upload();
    });
    ui.clearStart.addEventListener("click", () => {
      this.start = null;
      this.drawPreview();
    });
    ui.resolution.addEventListener("input", () => {
      if (this.start !== null) {
        const p = previewToWorld(this.start.px, this.start.py, this.previewScale, this.image?.naturalHeight ?? 0, this.resolutionM());
        this.start = { ...this.start, x: p.x, y: p.y };
      }
      this.drawPreview();
    });
    this.setUpPosePicker();
  }

  showError(message: string | null): void {
    this.ui.error.textContent = message ?? "";
    this.ui.error.hidden = message === null;
  }

  async load(selectId?: string): Promise<void> {
    try {
      this.worlds = await this.api.listWorlds();
    } catch (error) {
      this.ui.gallery.textContent = "";
      this.showError(error instanceof ApiError ? error.message : String(error));
      return;
    }
    this.renderGallery();
    const pick =
      this.worlds.find((w) => w.id === selectId) ??
      this.worlds.find((w) => w.id === this.selected?.id) ??
      this.worlds.find((w) => w.id === "labyrinth") ??
      this.worlds[0];
    if (pick) this.select(pick);
  }

  select(world: World): void {
    this.selected = world;
    for (const card of this.ui.gallery.querySelectorAll<HTMLElement>("[data-world]")) {
      const on = card.dataset["world"] === world.id;
      card.classList.toggle("selected", on);
      card.setAttribute("aria-selected", String(on));
    }
    this.onSelect(world);
  }

  private renderGallery(): void {
    const gallery = this.ui.gallery;
    gallery.textContent = "";
    for (const world of this.worlds) {
      const card = document.createElement("button");
      card.type = "button";
      card.className = "world-card";
      card.dataset["world"] = world.id;
      card.setAttribute("role", "option");
      card.title = `${world.name} (${world.source}), ${describeWorld(world)} at ${world.resolution_m * 100} cm/px`;
      const thumb = document.createElement("img");
      thumb.src = world.image_url;
      thumb.alt = "";
      thumb.loading = "lazy";
      const name = document.createElement("span");
      name.className = "world-name";
      name.textContent = world.name;
      const size = document.createElement("span");
      size.className = "world-size";
      size.textContent = describeWorld(world) + (world.source === "uploaded" ? " · uploaded" : "");
      card.append(thumb, name, size);
      card.addEventListener("click", () => this.select(world));
      gallery.append(card);
    }
  }

  private resolutionM(): number {
    const value = Number(this.ui.resolution.value);
    return Number.isFinite(value) && value > 0 ? value : 0.01;
  }

  private async choose(file: File): Promise<void> {
    this.showError(null);
    this.file = file;
    this.start = null;
    this.ui.submit.disabled = false;
    this.ui.dropText.textContent = `${file.name} (${file.size < 1024 ? `${file.size} bytes` : `${(file.size / 1024).toFixed(0)} KB`})`;
    this.image = null;
    const url = URL.createObjectURL(file);
    const image = new Image();
    image.src = url;
    try {
      await image.decode(); // PGM does not decode in browsers: no preview, the server still reads it
      this.image = image;
    } catch {
      this.image = null;
    }
    this.ui.previewWrap.hidden = this.image === null;
    this.drawPreview();
  }

  private drawPreview(): void {
    const canvas = this.ui.preview;
    const image = this.image;
    this.ui.clearStart.hidden = this.start === null;
    if (image === null) return;
    const width = canvas.parentElement?.clientWidth || 280;
    this.previewScale = width / image.naturalWidth;
    const height = Math.max(1, Math.round(image.naturalHeight * this.previewScale));
    const dpr = window.devicePixelRatio || 1;
    canvas.style.width = `${width}px`;
    canvas.style.height = `${height}px`;
    canvas.width = Math.round(width * dpr);
    canvas.height = Math.round(height * dpr);
    const ctx = canvas.getContext("2d");
    if (ctx === null) return;
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    ctx.imageSmoothingEnabled = false;
    ctx.drawImage(image, 0, 0, width, height);
    const w = image.naturalWidth * this.resolutionM();
    const h = image.naturalHeight * this.resolutionM();
    if (this.start === null) {
      this.ui.startHint.textContent = `${w.toFixed(2)} × ${h.toFixed(2)} m. Click to place the robot, drag to set its heading (optional: without it the server picks the roomiest spot).`;
      return;
    }
    const { px, py, theta, x, y } = this.start;
    ctx.beginPath();
    ctx.arc(px, py, 7, 0, 2 * Math.PI);
    ctx.fillStyle = "rgba(200, 16, 46, 0.35)";
    ctx.fill();
    ctx.lineWidth = 2;
    ctx.strokeStyle = "#c8102e";
    ctx.stroke();
    ctx.beginPath();
    ctx.moveTo(px, py);
    ctx.lineTo(px + 16 * Math.cos(theta), py - 16 * Math.sin(theta));
    ctx.lineWidth = 3;
    ctx.stroke();
    this.ui.startHint.textContent = `${w.toFixed(2)} × ${h.toFixed(2)} m. Start at x ${x.toFixed(2)} m, y ${y.toFixed(2)} m, heading ${((theta * 180) / Math.PI).toFixed(0)}°.`;
  }

  private setUpPosePicker(): void {
    const canvas = this.ui.preview;
    let dragging = false;
    const local = (event: PointerEvent): { px: number; py: number } => {
      const rect = canvas.getBoundingClientRect();
      return { px: event.clientX - rect.left, py: event.clientY - rect.top };
    };
    canvas.addEventListener("pointerdown", (event) => {
      if (this.image === null) return;
      const { px, py } = local(event);
      const p = previewToWorld(px, py, this.previewScale, this.image.naturalHeight, this.resolutionM());
      this.start = { ...p, theta: this.start?.theta ?? 0, px, py };
      dragging = true;
      canvas.setPointerCapture(event.pointerId);
      this.drawPreview();
    });
    canvas.addEventListener("pointermove", (event) => {
      if (!dragging || this.start === null) return;
      const { px, py } = local(event);
      const dx = px - this.start.px;
      const dy = py - this.start.py;
      if (dx * dx + dy * dy < 9) return;
      this.start.theta = dragHeading(dx, dy);
      this.drawPreview();
    });
    const end = (): void => {
      dragging = false;
    };
    canvas.addEventListener("pointerup", end);
    canvas.addEventListener("pointercancel", end);
  }

  private async upload(): Promise<void> {
    if (this.file === null) {
      this.showError("Choose an image file first.");
      return;
    }
    this.showError(null);
    const resolution = Number(this.ui.resolution.value);
    if (!Number.isFinite(resolution) || resolution <= 0) {
      this.showError("The resolution must be a positive number of metres per pixel, e.g. 0.01.");
      return;
    }
    this.ui.submit.disabled = true;
    this.ui.submit.textContent = "Uploading…";
    try {
      const { id } = await this.api.uploadWorld({
        image: this.file,
        filename: this.file.name,
        resolution,
        start: this.start ? [this.start.x, this.start.y, this.start.theta] : null,
        name: this.ui.name.value.trim(),
      });
      await this.load(id);
      this.ui.form.reset();
      this.file = null;
      this.image = null;
      this.start = null;
      this.ui.previewWrap.hidden = true;
      this.ui.form.closest("details")?.removeAttribute("open");
      this.ui.dropText.innerHTML = "Added. Drop another image here or <u>choose a file</u>";
    } catch (error) {
      this.showError(error instanceof ApiError ? error.message : `Uploading failed: ${String(error)}`);
      this.ui.submit.disabled = false;
    } finally {
      this.ui.submit.textContent = "Add world";
      if (this.file === null) this.ui.submit.disabled = true;
    }
  }
}
