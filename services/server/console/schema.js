// The holoplan wire schema, read at run time from the .proto files the server serves, so the
// console always speaks the server's own version of the protocol (no generated code to refresh).
//
// Messages are plain objects with the proto's snake_case field names; enums are their names
// ("OK", "BASE"), 64-bit integers are strings, and every field is present (defaults filled in).
/* global protobuf */

export class Schema {
  constructor(root, serviceName) {
    this.root = root;
    this.serviceName = serviceName;
    this.service = root.lookupService(serviceName);
    this.methods = new Map();
  }

  method(name) {
    let method = this.methods.get(name);
    if (method) return method;
    const rpc = this.service.methods[name];
    if (!rpc) throw new Error(`${this.serviceName} has no method ${name}`);
    rpc.resolve();
    const requestType = rpc.resolvedRequestType;
    const responseType = rpc.resolvedResponseType;
    method = {
      encode: (object) => requestType.encode(requestType.fromObject(object)).finish(),
      decode: (bytes) => responseType.toObject(responseType.decode(bytes), {
        enums: String, longs: String, defaults: true, arrays: true, oneofs: true,
      }),
      streaming: Boolean(rpc.responseStream),
    };
    this.methods.set(name, method);
    return method;
  }
}

// Fetches and parses every .proto file the server lists.
export async function loadSchema(serviceName) {
  const index = await (await fetch('/proto/index.json', { cache: 'no-store' })).json();
  const root = new protobuf.Root();
  const texts = await Promise.all(index.files.map(async (file) => {
    const response = await fetch(`/proto/${file}`, { cache: 'no-store' });
    if (!response.ok) throw new Error(`/proto/${file}: HTTP ${response.status}`);
    return response.text();
  }));
  for (const text of texts) protobuf.parse(text, root, { keepCase: true });
  root.resolveAll();
  return new Schema(root, serviceName);
}
