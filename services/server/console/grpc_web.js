// gRPC-Web over fetch: unary calls and server streams of the holoplan service.
//
// Contract:
// - Requests are `application/grpc-web+proto`, one length-prefixed frame; answers are read frame
//   by frame (flag 0x80 marks the trailers), and a trailers-only answer (grpc-status in the
//   HTTP headers) is understood too. A status other than OK rejects with a GrpcError that
//   carries the code's name, the message, and the field the message names.
// - Connection budget: a browser opens at most six HTTP/1.1 connections to one origin and
//   queues the rest, so this client never holds more than `maxStreams` streams open (a further
//   stream is refused at once, never queued) and runs at most `maxUnary` unary calls at a time
//   (the rest wait, in priority order). Calls on the stop lane (Stop, EmergencyStop) are never
//   queued nor counted: with 3 + 2 in use, the sixth connection is always free for them.

const CODES = [
  'OK', 'CANCELLED', 'UNKNOWN', 'INVALID_ARGUMENT', 'DEADLINE_EXCEEDED', 'NOT_FOUND',
  'ALREADY_EXISTS', 'PERMISSION_DENIED', 'RESOURCE_EXHAUSTED', 'FAILED_PRECONDITION', 'ABORTED',
  'OUT_OF_RANGE', 'UNIMPLEMENTED', 'INTERNAL', 'UNAVAILABLE', 'DATA_LOSS', 'UNAUTHENTICATED',
];

// A field path as the service writes it: `scene.obstacles[3].box.half_extents.x`.
const FIELD_PATH = /^[a-z_][a-z0-9_]*(\[\d+\])?(\.[a-z_][a-z0-9_]*(\[\d+\])?)*$/;

export class GrpcError extends Error {
  constructor(method, code, message) {
    super(message);
    this.method = method;
    this.code = code;
    this.codeName = CODES[code] ?? `CODE_${code}`;
    // "field.path: rule": the service names the offending field first.
    const colon = message.indexOf(': ');
    const head = colon > 0 ? message.slice(0, colon) : '';
    this.field = FIELD_PATH.test(head) ? head : null;
    this.rule = this.field ? message.slice(colon + 2) : message;
  }
}

function frame(bytes) {
  const out = new Uint8Array(5 + bytes.length);
  new DataView(out.buffer).setUint32(1, bytes.length);
  out.set(bytes, 5);
  return out;
}

function parseTrailers(text) {
  const trailers = {};
  for (const line of text.split('\r\n')) {
    const colon = line.indexOf(':');
    if (colon > 0) trailers[line.slice(0, colon).trim().toLowerCase()] = line.slice(colon + 1).trim();
  }
  return trailers;
}

function decodeMessage(value) {
  if (!value) return '';
  try {
    return decodeURIComponent(value);
  } catch {
    return value;
  }
}

// Frames of a response body as they arrive: calls onData(bytes) per message, returns trailers.
async function readFrames(body, onData) {
  const reader = body.getReader();
  let buffer = new Uint8Array(0);
  let trailers = null;
  for (;;) {
    const { done, value } = await reader.read();
    if (value) {
      const joined = new Uint8Array(buffer.length + value.length);
      joined.set(buffer);
      joined.set(value, buffer.length);
      buffer = joined;
    }
    let offset = 0;
    while (buffer.length - offset >= 5) {
      const flag = buffer[offset];
      const length = new DataView(buffer.buffer, buffer.byteOffset + offset + 1, 4).getUint32(0);
      if (buffer.length - offset - 5 < length) break;
      const payload = buffer.subarray(offset + 5, offset + 5 + length);
      offset += 5 + length;
      if (flag & 0x80) {
        trailers = parseTrailers(new TextDecoder().decode(payload));
      } else {
        onData(payload.slice());
      }
    }
    buffer = buffer.slice(offset);
    if (done) return trailers;
  }
}

export class Client {
  // schema: see schema.js; token(): the operator token or null; onCall(event): traffic log.
  constructor(schema, { token = () => null, maxStreams = 3, maxUnary = 2, onCall = () => {} } = {}) {
    this.schema = schema;
    this.token = token;
    this.maxStreams = maxStreams;
    this.maxUnary = maxUnary;
    this.onCall = onCall;
    this.openStreams = 0;
    this.runningUnary = 0;
    this.waiting = []; // { priority, start }
  }

  headers(timeoutMs) {
    const headers = {
      'content-type': 'application/grpc-web+proto',
      'x-grpc-web': '1',
      'x-user-agent': 'holoplan-console/1',
    };
    if (timeoutMs) headers['grpc-timeout'] = `${Math.ceil(timeoutMs)}m`;
    const token = this.token();
    if (token) headers.authorization = `Bearer ${token}`;
    return headers;
  }

  async post(name, request, { timeoutMs, signal, onMessage }) {
    const method = this.schema.method(name);
    const body = frame(method.encode(request));
    const response = await fetch(`/${this.schema.serviceName}/${name}`, {
      method: 'POST',
      headers: this.headers(timeoutMs),
      body,
      signal,
      cache: 'no-store',
    });
    const headerStatus = response.headers.get('grpc-status');
    if (headerStatus !== null) {
      // Trailers-only: the whole answer is a status.
      const code = Number(headerStatus);
      if (code !== 0) throw new GrpcError(name, code, decodeMessage(response.headers.get('grpc-message')));
      return;
    }
    if (!response.ok || !response.body) {
      throw new GrpcError(name, 14, `HTTP ${response.status} from the server`);
    }
    const trailers = await readFrames(response.body, (bytes) => onMessage(method.decode(bytes)));
    if (!trailers) throw new GrpcError(name, 14, 'the answer ended without a status (connection lost?)');
    const code = Number(trailers['grpc-status'] ?? 2);
    if (code !== 0) throw new GrpcError(name, code, decodeMessage(trailers['grpc-message']));
  }

  // A unary call. lane 'stop' skips the queue; priority orders the queue (higher first).
  async unary(name, request, { timeoutMs = 15000, lane = 'normal', priority = 0 } = {}) {
    const stopLane = lane === 'stop';
    if (!stopLane) await this.acquireUnary(priority);
    const started = performance.now();
    try {
      let answer = null;
      await this.post(name, request, {
        timeoutMs,
        onMessage: (message) => { answer = message; },
      });
      if (answer === null) throw new GrpcError(name, 13, 'a unary answer without a message');
      this.onCall({ name, ok: true, ms: performance.now() - started });
      return answer;
    } catch (error) {
      this.onCall({ name, ok: false, ms: performance.now() - started, error });
      throw error;
    } finally {
      if (!stopLane) this.releaseUnary();
    }
  }

  // A server stream: onMessage per message; resolves when it ends OK, rejects with GrpcError
  // otherwise. `signal` cancels it (then it resolves with 'cancelled'). Refused at once when the
  // stream budget is spent.
  async stream(name, request, onMessage, { signal } = {}) {
    if (this.openStreams >= this.maxStreams) {
      throw new GrpcError(name, 8, `the console keeps at most ${this.maxStreams} streams open; ${name} would be one more`);
    }
    this.openStreams += 1;
    try {
      await this.post(name, request, { signal, onMessage });
      return 'ended';
    } catch (error) {
      if (signal?.aborted) return 'cancelled';
      throw error;
    } finally {
      this.openStreams -= 1;
    }
  }

  acquireUnary(priority) {
    if (this.runningUnary < this.maxUnary) {
      this.runningUnary += 1;
      return Promise.resolve();
    }
    return new Promise((resolve) => {
      this.waiting.push({ priority, start: resolve });
      this.waiting.sort((a, b) => b.priority - a.priority);
    });
  }

  releaseUnary() {
    const next = this.waiting.shift();
    if (next) next.start();
    else this.runningUnary -= 1;
  }
}
