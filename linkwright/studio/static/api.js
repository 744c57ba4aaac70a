// The studio's HTTP/JSON interface (docs/studio-api.md): JSON requests, the error shape,
// and jobs followed over their server-sent event stream.

/** A 4xx/5xx answer: {error: {message, source, field}} as an exception. */
export class ApiError extends Error {
  constructor(status, error) {
    const e = error && typeof error === "object" ? error : {};
    super(typeof e.message === "string" ? e.message : `HTTP ${status}`);
    this.name = "ApiError";
    this.status = status;
    this.source = e.source ?? null;
    this.field = e.field ?? null;
  }
}

/** One JSON request; ``signal`` (an AbortSignal) withdraws it, as a newer one replaces it. */
export async function request(method, url, body, signal = undefined) {
  const options = { method, headers: { Accept: "application/json" }, signal };
  if (body !== undefined) {
    options.headers["Content-Type"] = "application/json";
    options.body = JSON.stringify(body);
  }
  let response;
  try {
    response = await fetch(url, options);
  } catch (exc) {
    throw new ApiError(0, { message: `cannot reach the studio server (${exc.message})` });
  }
  const text = await response.text();
  let data = null;
  try {
    data = text ? JSON.parse(text) : null;
  } catch {
    data = null;
  }
  if (!response.ok) {
    const error = data && data.error ? data.error : { message: `${method} ${url}: HTTP ${response.status}` };
    throw new ApiError(response.status, error);
  }
  return data;
}

export const get = (url) => request("GET", url);
export const post = (url, body, signal = undefined) => request("POST", url, body ?? {}, signal);

/**
 * Follow job `id`'s event stream. `on` has progress(data), done(result), failed({message,
 * status}), cancelled(); exactly one of the last three is called. Returns {close,
 * settle(state)}; `settle` ends the job from a state learnt elsewhere (the cancel answer).
 */
export function followJob(id, on) {
  let finished = false;
  let source = null;
  let poll = null;

  const finish = (kind, data) => {
    if (finished) return;
    finished = true;
    if (source) source.close();
    if (poll) clearTimeout(poll);
    if (kind === "done") on.done?.(data?.result);
    else if (kind === "failed") on.failed?.(data ?? { message: "the job failed", status: 3 });
    else on.cancelled?.();
  };

  const fromState = (job) => {
    if (!job) return false;
    if (job.state === "done") finish("done", { result: job.result });
    else if (job.state === "failed") {
      const e = job.error || {};
      finish("failed", { message: e.message || "the job failed", status: e.status ?? 3 });
    } else if (job.state === "cancelled") finish("cancelled", {});
    else return false;
    return true;
  };

  // The stream broke before its last event: ask for the job's state until it ends.
  const pollState = async () => {
    if (finished) return;
    try {
      const job = await get(`/api/jobs/${encodeURIComponent(id)}`);
      if (job && job.progress) on.progress?.(job.progress);
      if (fromState(job)) return;
    } catch (exc) {
      if (exc instanceof ApiError && exc.status === 404) {
        finish("failed", { message: exc.message, status: 3 });
        return;
      }
    }
    poll = setTimeout(pollState, 1000);
  };

  const parse = (event) => {
    try {
      return JSON.parse(event.data);
    } catch {
      return {};
    }
  };

  source = new EventSource(`/api/jobs/${encodeURIComponent(id)}/events`);
  source.addEventListener("progress", (e) => {
    if (!finished) on.progress?.(parse(e));
  });
  source.addEventListener("done", (e) => finish("done", parse(e)));
  source.addEventListener("failed", (e) => finish("failed", parse(e)));
  source.addEventListener("cancelled", (e) => finish("cancelled", parse(e)));
  source.addEventListener("error", () => {
    if (finished) return;
    source.close();
    pollState();
  });

  return {
    close() {
      finished = true;
      source.close();
      if (poll) clearTimeout(poll);
    },
    settle(state) {
      return fromState(state);
    },
    get finished() {
      return finished;
    },
  };
}

/** Read a File as text. */
export function readText(file) {
  return new Promise((resolve, reject) => {
    const reader = new FileReader();
    reader.onload = () => resolve(String(reader.result));
    reader.onerror = () => reject(reader.error);
    reader.readAsText(file);
  });
}

/** Offer `text` as a download named `name`. */
export function download(name, text, type = "application/json") {
  const url = URL.createObjectURL(new Blob([text], { type }));
  const a = document.createElement("a");
  a.href = url;
  a.download = name;
  document.body.appendChild(a);
  a.click();
  a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 1000);
}
