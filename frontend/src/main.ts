/** Entry point of the dashboard: wires the page's elements to their modules. */

import { checkHealth, showHealth } from "./health";

/** How often the connection indicator asks the server again. */
const HEALTH_POLL_MS = 10_000;

function byTestId<T extends HTMLElement>(testId: string): T {
  const element = document.querySelector<T>(`[data-testid="${testId}"]`);
  if (element === null) {
    throw new Error(`index.html has no element with data-testid="${testId}"`);
  }
  return element;
}

function watchHealth(indicator: HTMLElement): void {
  const poll = async (): Promise<void> => {
    showHealth(indicator, await checkHealth());
    window.setTimeout(() => void poll(), HEALTH_POLL_MS);
  };
  showHealth(indicator, { kind: "checking" });
  void poll();
}

watchHealth(byTestId("health"));
