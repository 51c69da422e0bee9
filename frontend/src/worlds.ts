/**
 * World choice: the gallery of bundled and uploaded worlds (thumbnails from the server), and the
 * upload form — an image (file picker or drag and drop) with an optional ROS map_server YAML, the
 * resolution, origin, negate and thresholds (filled from the YAML), and the start pose set on the
 * preview (click = position, drag = heading). The preview shows the walls the simulator will use
 * (map_server's rule, world_upload.ts) on a smoothly reduced copy, and offers "Invert" when the
 * image looks inverted. Server errors are shown in words next to the form.
 */

import { Api, ApiError, type World } from "./api";
import {
  baseName,
  binarise,
  checkRule,
  DEFAULT_RULE,
  decodePgm,
  describeImage,
  greyNote,
  greyToRgba,
  type ImageRule,
  isPgm,
  isYamlFile,
  looksInverted,
  type MapYamlFields,
  paintClasses,
  parseMapYaml,
  previewToWorldAt,
  workingSize,
  worldToPreview,
} from "./world_upload";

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
  // The map_server part of the form; looked up in `form` by id when not given.
  yamlInput?: HTMLInputElement;
  yamlText?: HTMLElement;
  yamlClear?: HTMLButtonElement;
  originX?: HTMLInputElement;
  originY?: HTMLInputElement;
  negate?: HTMLInputElement;
  occupiedThresh?: HTMLInputElement;
  freeThresh?: HTMLInputElement;
  previewNote?: HTMLElement;
  invertBox?: HTMLElement;
  invertText?: HTMLElement;
  invertButton?: HTMLButtonElement;
}

type FullUi = Required<WorldsUi>;

function inForm<T extends HTMLElement>(form: HTMLFormElement, id: string): T {
  const element = form.querySelector<T>(`#${id}`);
  if (element === null) throw new Error(`the upload form has no element with id="${id}"`);
  return element;
}

function completeUi(ui: WorldsUi): FullUi {
  const f = ui.form;
  return {
    ...ui,
    yamlInput: ui.yamlInput ?? inForm(f, "world-yaml"),
    yamlText: ui.yamlText ?? inForm(f, "yaml-text"),
    yamlClear: ui.yamlClear ?? inForm(f, "yaml-clear"),
    originX: ui.originX ?? inForm(f, "upload-origin-x"),
    originY: ui.originY ?? inForm(f, "upload-origin-y"),
    negate: ui.negate ?? inForm(f, "upload-negate"),
    occupiedThresh: ui.occupiedThresh ?? inForm(f, "upload-occupied-thresh"),
    freeThresh: ui.freeThresh ?? inForm(f, "upload-free-thresh"),
    previewNote: ui.previewNote ?? inForm(f, "preview-note"),
    invertBox: ui.invertBox ?? inForm(f, "invert-suggestion"),
    invertText: ui.invertText ?? inForm(f, "invert-text"),
    invertButton: ui.invertButton ?? inForm(f, "world-invert"),
  };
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

const YAML_NONE = "none: the fields below say how to read the image";
const DROP_EMPTY = "Drop an image (and its map_server .yaml) here or <u>choose files</u>";

function sizeText(size: number): string {
  return size < 1024 ? `${size} bytes` : `${(size / 1024).toFixed(0)} KB`;
}

/** The picture to preview: PGM decoded here (browsers cannot), the rest by the browser. */
async function decodePicture(file: File): Promise<ImageBitmap> {
  const head = new Uint8Array(await file.slice(0, 3).arrayBuffer());
  if (isPgm(head)) {
    const pgm = decodePgm(new Uint8Array(await file.arrayBuffer()));
    if (pgm === null) throw new Error("unreadable PGM");
    return createImageBitmap(new ImageData(greyToRgba(pgm) as Uint8ClampedArray<ArrayBuffer>, pgm.width, pgm.height));
  }
  return createImageBitmap(file);
}

interface Reduced {
  width: number;
  height: number;
  rgba: Uint8ClampedArray;
}

export class WorldPicker {
  worlds: World[] = [];
  selected: World | null = null;
  onSelect: (world: World) => void = () => undefined;
  private readonly ui: FullUi;
  private file: File | null = null;
  private yamlFile: File | null = null;
  private yaml: MapYamlFields | null = null;
  /** The chosen image, decoded at full size (its size is the world's), and its reduced copy. */
  private picture: ImageBitmap | null = null;
  private reduced: Reduced | null = null;
  private walls: HTMLCanvasElement | null = null; // the binarised reduced copy, drawn scaled
  private generation = 0; // the latest image chosen: older decodes are dropped
  private previewScale = 1;
  private start: { x: number; y: number; theta: number; px: number; py: number } | null = null;

  constructor(
    private readonly api: Api,
    ui: WorldsUi,
  ) {
    this.ui = completeUi(ui);
    const full = this.ui;
    full.fileInput.addEventListener("change", () => void this.chooseFiles(Array.from(full.fileInput.files ?? [])));
    full.yamlInput.addEventListener("change", () => void this.chooseFiles(Array.from(full.yamlInput.files ?? []), true));
    for (const type of ["dragenter", "dragover"]) {
      full.dropZone.addEventListener(type, (event) => {
        event.preventDefault();
        full.dropZone.classList.add("dragging");
      });
    }
    for (const type of ["dragleave", "drop"]) {
      full.dropZone.addEventListener(type, () => full.dropZone.classList.remove("dragging"));
    }
    full.dropZone.addEventListener("drop", (event) => {
      event.preventDefault();
      void this.chooseFiles(Array.from((event as DragEvent).dataTransfer?.files ?? []));
    });
    full.form.addEventListener("submit", (event) => {
      event.preventDefault();
      void this.upload();
    });
    full.clearStart.addEventListener("click", () => {
      this.start = null;
      this.drawPreview();
    });
    full.yamlClear.addEventListener("click", () => this.clearYaml());
    const placementChanged = (): void => {
      if (this.start !== null && this.picture !== null) {
        const p = previewToWorldAt(this.start.px, this.start.py, this.previewScale, this.picture.height, this.resolutionM(), this.origin());
        this.start = { ...this.start, x: p.x, y: p.y };
      }
      this.drawPreview();
    };
    for (const input of [full.resolution, full.originX, full.originY]) input.addEventListener("input", placementChanged);
    for (const input of [full.negate, full.occupiedThresh, full.freeThresh]) {
      input.addEventListener("input", () => this.rebinarise());
      input.addEventListener("change", () => this.rebinarise());
    }
    full.invertButton.addEventListener("click", () => {
      this.showError(null); // e.g. the server's "it looks inverted", which this answers
      full.negate.checked = !full.negate.checked;
      this.rebinarise();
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

  // ------------------------------------------------------------------ the form's values

  private resolutionM(): number {
    const value = Number(this.ui.resolution.value);
    return Number.isFinite(value) && value > 0 ? value : 0.01;
  }

  private origin(): [number, number] {
    const x = Number(this.ui.originX.value);
    const y = Number(this.ui.originY.value);
    return [Number.isFinite(x) ? x : 0, Number.isFinite(y) ? y : 0];
  }

  /** The rule in the form; a threshold left empty or unreadable counts as map_server's default. */
  private rule(): ImageRule {
    const read = (input: HTMLInputElement, fallback: number): number =>
      input.value.trim() === "" ? fallback : Number(input.value);
    return {
      negate: this.ui.negate.checked,
      occupiedThresh: read(this.ui.occupiedThresh, DEFAULT_RULE.occupiedThresh),
      freeThresh: read(this.ui.freeThresh, DEFAULT_RULE.freeThresh),
    };
  }

  // ------------------------------------------------------------------ choosing files

  /** Files from either input or a drop: YAML to the YAML slot, the first image to the image. */
  private async chooseFiles(files: File[], fromYamlInput = false): Promise<void> {
    const yaml = files.find((f) => isYamlFile(f.name, f.type));
    const image = files.find((f) => !isYamlFile(f.name, f.type));
    if (yaml) await this.chooseYaml(yaml, !fromYamlInput);
    if (image) await this.chooseImage(image);
  }

  private async chooseYaml(file: File, routed: boolean): Promise<void> {
    this.showError(null);
    this.yamlFile = file;
    if (routed) {
      // Chosen in the image input or dropped: show it in the YAML slot too.
      try {
        const transfer = new DataTransfer();
        transfer.items.add(file);
        this.ui.yamlInput.files = transfer.files;
      } catch {
        // an old browser: the slot's text below says which file it is
      }
    }
    let text = "";
    try {
      text = await file.text();
    } catch {
      text = "";
    }
    const { fields, problems } = parseMapYaml(text);
    this.yaml = fields;
    const ui = this.ui;
    if (fields.resolution !== undefined) ui.resolution.value = String(fields.resolution);
    if (fields.origin !== undefined) {
      ui.originX.value = String(fields.origin[0]);
      ui.originY.value = String(fields.origin[1]);
    }
    ui.negate.checked = fields.negate ?? DEFAULT_RULE.negate;
    ui.occupiedThresh.value = String(fields.occupiedThresh ?? DEFAULT_RULE.occupiedThresh);
    ui.freeThresh.value = String(fields.freeThresh ?? DEFAULT_RULE.freeThresh);
    const read = [
      fields.resolution !== undefined ? `${fields.resolution} m/px` : null,
      fields.origin !== undefined ? `origin (${fields.origin[0]}, ${fields.origin[1]})` : null,
      fields.negate ? "negate" : null,
      fields.mode !== undefined && fields.mode !== "trinary" ? `mode ${fields.mode}` : null,
      fields.start !== undefined ? "a start pose" : null,
    ].filter((part): part is string => part !== null);
    const summary = read.length > 0 ? read.join(", ") : "no fields the form shows";
    ui.yamlText.textContent = `${file.name}: ${summary}${problems.length > 0 ? `. ${problems.join("; ")} (the server will say more)` : ""}`;
    ui.yamlText.classList.toggle("problem", problems.length > 0);
    ui.yamlClear.hidden = false;
    this.placeYamlStart();
    if (this.file === null) {
      const wanted = fields.image !== undefined ? ` (${baseName(fields.image)})` : "";
      ui.dropText.innerHTML = "";
      ui.dropText.append(`Now drop or choose its image${wanted}`);
      ui.submit.disabled = true;
    }
    this.rebinarise();
  }

  private clearYaml(): void {
    this.yamlFile = null;
    this.yaml = null;
    this.ui.yamlInput.value = "";
    this.ui.yamlText.textContent = YAML_NONE;
    this.ui.yamlText.classList.remove("problem");
    this.ui.yamlClear.hidden = true;
  }

  /** The YAML's start pose on the preview, unless one was placed by hand. */
  private placeYamlStart(): void {
    const start = this.yaml?.start;
    if (start === undefined || this.picture === null) return;
    const { px, py } = worldToPreview(start[0], start[1], this.previewScale, this.picture.height, this.resolutionM(), this.origin());
    this.start = { x: start[0], y: start[1], theta: start[2], px, py };
  }

  private async chooseImage(file: File): Promise<void> {
    this.showError(null);
    const generation = ++this.generation;
    const ui = this.ui;
    this.file = file;
    this.start = null;
    this.picture?.close();
    this.picture = null;
    this.reduced = null;
    this.walls = null;
    ui.submit.disabled = false;
    ui.dropText.textContent = `${file.name} (${sizeText(file.size)})`;
    ui.startHint.textContent = `Reading ${file.name}…`; // never the last image's size
    ui.previewNote.hidden = true;
    ui.invertBox.hidden = true;
    ui.preview.removeAttribute("data-rendered");
    // Shown at once, so that the preview can be measured; the canvas appears once it is drawn.
    ui.previewWrap.hidden = false;
    ui.preview.style.visibility = "hidden";
    let picture: ImageBitmap | null = null;
    try {
      picture = await decodePicture(file);
    } catch {
      picture = null; // not an image the browser reads: no preview, the server still judges it
    }
    if (generation !== this.generation) {
      picture?.close();
      return;
    }
    this.picture = picture;
    ui.previewWrap.hidden = picture === null;
    if (picture === null) {
      ui.dropText.textContent = `${file.name} (${sizeText(file.size)}) — no preview; the server reads it when you add it`;
      return;
    }
    await this.reduce(generation);
  }

  /** The reduced copy of the picture, one pixel per device pixel of the preview at most. */
  private async reduce(generation: number): Promise<void> {
    const picture = this.picture;
    if (picture === null) return;
    const cssWidth = this.ui.preview.parentElement?.clientWidth || 280;
    const { width, height } = workingSize(picture.width, picture.height, cssWidth, window.devicePixelRatio || 1);
    let source: ImageBitmap = picture;
    if (width !== picture.width) {
      source = await createImageBitmap(picture, { resizeWidth: width, resizeHeight: height, resizeQuality: "high" });
    }
    if (generation !== this.generation) {
      if (source !== picture) source.close();
      return;
    }
    const scratch = document.createElement("canvas");
    scratch.width = width;
    scratch.height = height;
    const ctx = scratch.getContext("2d", { willReadFrequently: true });
    if (ctx === null) return;
    ctx.drawImage(source, 0, 0);
    if (source !== picture) source.close();
    this.reduced = { width, height, rgba: ctx.getImageData(0, 0, width, height).data };
    this.placeYamlStart();
    this.rebinarise();
  }

  /** Threshold the reduced copy with the form's rule, then draw it (and say what it shows). */
  private rebinarise(): void {
    const reduced = this.reduced;
    const ui = this.ui;
    if (reduced === null) {
      this.drawPreview();
      return;
    }
    const rule = this.rule();
    const valid = checkRule(rule) === null;
    const shown = valid ? rule : { ...DEFAULT_RULE, negate: rule.negate };
    const binarised = binarise(reduced.rgba, reduced.width, reduced.height, shown);
    const walls = this.walls ?? document.createElement("canvas");
    walls.width = reduced.width;
    walls.height = reduced.height;
    const ctx = walls.getContext("2d");
    if (ctx === null) return;
    const pixels = ctx.createImageData(reduced.width, reduced.height);
    paintClasses(binarised, pixels.data);
    ctx.putImageData(pixels, 0, 0);
    this.walls = walls;

    const inverted = looksInverted(reduced.rgba, reduced.width, reduced.height, shown);
    ui.invertBox.hidden = !inverted;
    ui.invertText.textContent = rule.negate
      ? "With negate this looks inverted: black walls on white?"
      : "This looks inverted: white walls on black?";
    ui.invertButton.textContent = rule.negate ? "Invert back" : "Invert";
    const note = valid ? greyNote(binarised, shown) : checkRule(rule);
    ui.previewNote.textContent = note ?? "";
    ui.previewNote.hidden = note === null;
    ui.preview.dataset["rendered"] = `${shown.negate ? 1 : 0} ${shown.occupiedThresh} ${shown.freeThresh}`;
    this.drawPreview();
  }

  private drawPreview(): void {
    const canvas = this.ui.preview;
    const picture = this.picture;
    this.ui.clearStart.hidden = this.start === null;
    if (picture === null || this.walls === null) return;
    const width = canvas.parentElement?.clientWidth || 280;
    this.previewScale = width / picture.width;
    const height = Math.max(1, Math.round(picture.height * this.previewScale));
    const dpr = window.devicePixelRatio || 1;
    canvas.style.width = `${width}px`;
    canvas.style.height = `${height}px`;
    canvas.width = Math.round(width * dpr);
    canvas.height = Math.round(height * dpr);
    const ctx = canvas.getContext("2d");
    if (ctx === null) return;
    ctx.setTransform(1, 0, 0, 1, 0, 0);
    // The walls were thresholded at (at most) this canvas's size: draw them pixel for pixel.
    ctx.imageSmoothingEnabled = false;
    ctx.drawImage(this.walls, 0, 0, canvas.width, canvas.height);
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    canvas.style.visibility = "";
    const size = describeImage(picture.width, picture.height, this.resolutionM());
    if (this.start === null) {
      this.ui.startHint.textContent = `${size}. Black is wall, as the simulator will have it. Click to place the robot, drag to set its heading (optional: without it the server picks the roomiest spot).`;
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
    this.ui.startHint.textContent = `${size}. Start at x ${x.toFixed(2)} m, y ${y.toFixed(2)} m, heading ${((theta * 180) / Math.PI).toFixed(0)}°.`;
  }

  private setUpPosePicker(): void {
    const canvas = this.ui.preview;
    let dragging = false;
    const local = (event: PointerEvent): { px: number; py: number } => {
      const rect = canvas.getBoundingClientRect();
      return { px: event.clientX - rect.left, py: event.clientY - rect.top };
    };
    canvas.addEventListener("pointerdown", (event) => {
      if (this.picture === null) return;
      const { px, py } = local(event);
      const p = previewToWorldAt(px, py, this.previewScale, this.picture.height, this.resolutionM(), this.origin());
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

  // ------------------------------------------------------------------ uploading

  private async upload(): Promise<void> {
    if (this.file === null) {
      this.showError(this.yamlFile !== null ? "Choose the image that goes with the YAML." : "Choose an image file first.");
      return;
    }
    this.showError(null);
    const resolution = Number(this.ui.resolution.value);
    if (!Number.isFinite(resolution) || resolution <= 0) {
      this.showError("The resolution must be a positive number of metres per pixel, e.g. 0.01.");
      return;
    }
    const origin = [Number(this.ui.originX.value || 0), Number(this.ui.originY.value || 0)] as const;
    if (!origin.every(Number.isFinite)) {
      this.showError("The origin must be two numbers of metres: where the image's lower-left corner lies.");
      return;
    }
    const rule = this.rule();
    const problem = checkRule(rule);
    if (problem !== null) {
      this.showError(problem);
      return;
    }
    const ui = this.ui;
    ui.submit.disabled = true;
    ui.submit.textContent = "Uploading…";
    try {
      const { id } = await this.api.uploadWorld({
        image: this.file,
        filename: this.file.name,
        yaml: this.yamlFile === null ? null : { file: this.yamlFile, filename: this.yamlFile.name },
        resolution,
        origin: [origin[0], origin[1]],
        negate: rule.negate,
        occupiedThresh: rule.occupiedThresh,
        freeThresh: rule.freeThresh,
        start: this.start ? [this.start.x, this.start.y, this.start.theta] : null,
        name: ui.name.value.trim(),
      });
      await this.load(id);
      ui.form.reset();
      this.clearYaml();
      this.generation += 1;
      this.file = null;
      this.picture?.close();
      this.picture = null;
      this.reduced = null;
      this.walls = null;
      this.start = null;
      ui.previewWrap.hidden = true;
      ui.previewNote.hidden = true;
      ui.invertBox.hidden = true;
      ui.form.closest("details")?.removeAttribute("open");
      ui.dropText.innerHTML = `Added. ${DROP_EMPTY}`;
    } catch (error) {
      this.showError(error instanceof ApiError ? error.message : `Uploading failed: ${String(error)}`);
      ui.submit.disabled = false;
    } finally {
      ui.submit.textContent = "Add world";
      if (this.file === null) ui.submit.disabled = true;
    }
  }
}
