/**
 * Just enough of the DOM for widgets built with createElement (no layout, no canvas): elements
 * with children, attributes, dataset, form properties and event listeners.
 */

type Listener = (event: { type: string; target: FakeElement }) => void;

export class FakeElement {
  readonly children: FakeElement[] = [];
  readonly dataset: Record<string, string> = {};
  readonly style: Record<string, string> = {};
  readonly attributes = new Map<string, string>();
  readonly classList = {
    add: (...names: string[]): void => {
      const have = new Set(this.className.split(" ").filter((n) => n !== ""));
      for (const name of names) have.add(name);
      this.className = [...have].join(" ");
    },
    contains: (name: string): boolean => this.className.split(" ").includes(name),
  };
  className = "";
  hidden = false;
  disabled = false;
  textContent: string | null = "";
  type = "";
  min = "";
  max = "";
  step = "";
  value = "";
  clientWidth = 320;
  parent: FakeElement | null = null;
  private readonly listeners = new Map<string, Listener[]>();

  constructor(
    readonly tagName: string,
    readonly ownerDocument: FakeDocument,
  ) {}

  append(...nodes: FakeElement[]): void {
    for (const node of nodes) {
      node.parent = this;
      this.children.push(node);
    }
  }

  replaceChildren(): void {
    this.children.length = 0;
  }

  setAttribute(name: string, value: string): void {
    this.attributes.set(name, value);
  }

  getAttribute(name: string): string | null {
    return this.attributes.get(name) ?? null;
  }

  addEventListener(type: string, listener: Listener): void {
    this.listeners.set(type, [...(this.listeners.get(type) ?? []), listener]);
  }

  /** Fire an event at this element's listeners. */
  dispatch(type: string): void {
    for (const listener of this.listeners.get(type) ?? []) listener({ type, target: this });
  }

  /** This element and everything under it, depth first. */
  *all(): Generator<FakeElement> {
    yield this;
    for (const child of this.children) yield* child.all();
  }

  /** The first element under this one (or itself) with this data-testid. */
  find(testId: string): FakeElement | undefined {
    for (const element of this.all()) if (element.dataset.testid === testId) return element;
    return undefined;
  }

  findClass(name: string): FakeElement[] {
    return [...this.all()].filter((element) => element.classList.contains(name));
  }
}

export class FakeDocument {
  createElement(tagName: string): FakeElement {
    return new FakeElement(tagName, this);
  }
}

/** A container element, typed as the widgets want it. */
export function fakeContainer(): { element: FakeElement; html: HTMLElement } {
  const element = new FakeDocument().createElement("div");
  return { element, html: element as unknown as HTMLElement };
}
