/** The downloads menu: links to the session's saved map files, enabled once they exist. */

import { downloadUrl } from "./api";

/** Left out of the snapshots written while a session runs (building it takes too long). */
export const FINAL_ONLY = new Set(["map_quadtree.pickle"]);

/**
 * Point the links at the session's files once a snapshot exists (`available`); files written
 * only when a run pauses or ends wait for `final`.
 */
export function updateDownloads(
  menu: HTMLElement,
  sessionId: string | null,
  available: boolean,
  final = true,
): void {
  for (const link of menu.querySelectorAll<HTMLAnchorElement>("a[data-file]")) {
    const file = link.dataset["file"] ?? "";
    if (sessionId !== null && available && (final || !FINAL_ONLY.has(file))) {
      link.href = downloadUrl(sessionId, file);
      link.download = file;
      link.removeAttribute("aria-disabled");
    } else {
      link.removeAttribute("href");
      link.setAttribute("aria-disabled", "true");
    }
  }
}
