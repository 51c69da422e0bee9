/**
 * Log replay: upload a recorded log (a session's own log.jsonl, a CARMEN .log/.clf, gzip or
 * not, or a BreezySLAM .dat) and hand its id to the dashboard, which replays it as a session
 * with the Run panel's particles, step limit and speed. A log the server cannot read is
 * refused in words, with the line number it stopped at.
 */

import { type Api, ApiError } from "./api";

export interface ReplayElements {
  form: HTMLFormElement;
  file: HTMLInputElement;
  submit: HTMLButtonElement;
  error: HTMLElement;
}

export class LogReplay {
  /** Called with the uploaded log's id; the dashboard creates and starts the session. */
  onReplay: ((logId: string) => Promise<void>) | null = null;

  constructor(
    private readonly api: Api,
    private readonly ui: ReplayElements,
  ) {
    ui.file.addEventListener("change", () => {
      this.showError(null);
      ui.submit.disabled = this.chosen() === null;
    });
    ui.form.addEventListener("submit", (event) => {
      event.preventDefault();
      void this.replay();
    });
  }

  private chosen(): File | null {
    return this.ui.file.files?.[0] ?? null;
  }

  private async replay(): Promise<void> {
    const file = this.chosen();
    if (file === null) return;
    const label = this.ui.submit.textContent;
    this.ui.submit.disabled = true;
    this.ui.submit.textContent = "Uploading…";
    this.showError(null);
    try {
      const { id } = await this.api.uploadLog(file, file.name);
      await this.onReplay?.(id);
    } catch (error) {
      this.showError(error instanceof ApiError ? error.message : `Replaying failed: ${String(error)}`);
    } finally {
      this.ui.submit.textContent = label;
      this.ui.submit.disabled = this.chosen() === null;
    }
  }

  private showError(message: string | null): void {
    this.ui.error.textContent = message ?? "";
    this.ui.error.hidden = message === null;
  }
}
