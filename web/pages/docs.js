// The API reference, rendered from /api/openapi.json as text: each operation with its parameters,
// request body and responses, schemas expanded (references resolved, cycles cut).
'use strict';

function el(tag, attrs = {}, ...children) {
  const e = document.createElement(tag);
  for (const [k, v] of Object.entries(attrs)) e.setAttribute(k, v);
  for (const c of children) e.append(c);
  return e;
}

/** A schema as indented text lines: `name: type (constraints) — description`. */
function describe(doc, schema, indent = '', seen = new Set()) {
  if (!schema) return [];
  if (schema.$ref) {
    const name = schema.$ref.split('/').pop();
    if (seen.has(name)) return [`${indent}(${name}, see above)`];
    return describe(doc, doc.components.schemas[name], indent, new Set([...seen, name]));
  }
  // A rule across fields (a `not` the server applies): its words.
  if (schema.not && !schema.type && !schema.properties) {
    return [`${indent}rule: ${schema.description || 'not ' + describe(doc, schema.not).join(' ').trim()}`];
  }
  // An object of its own with rules beside it (allOf) is drawn as the object, then its rules.
  const own = schema.type !== undefined || schema.properties !== undefined;
  for (const key of ['oneOf', 'anyOf', 'allOf']) {
    if (schema[key] && !own) {
      const parts = schema[key].filter(s => s.type !== 'null');
      const nullable = parts.length < schema[key].length ? ' (or null)' : '';
      if (parts.length === 1) return describe(doc, parts[0], indent, seen).map((l, i) => i ? l : l + nullable);
      return [`${indent}${key === 'allOf' ? 'all of' : 'one of'}:`, ...parts.flatMap(p => describe(doc, p, indent + '  ', seen))];
    }
  }
  const type = Array.isArray(schema.type) ? schema.type.join(' | ') : (schema.type || 'any');
  const limits = ['minimum', 'maximum', 'exclusiveMinimum', 'minLength', 'maxLength', 'minItems', 'maxItems',
    'pattern', 'format'].filter(k => schema[k] !== undefined).map(k => `${k} ${schema[k]}`);
  if (schema.const !== undefined) limits.unshift(`= ${JSON.stringify(schema.const)}`);
  if (schema.enum) limits.unshift(`one of ${schema.enum.map(v => JSON.stringify(v)).join(', ')}`);
  const head = `${type}${limits.length ? ' (' + limits.join(', ') + ')' : ''}${schema.description ? ' — ' + schema.description : ''}`;
  const lines = [`${indent}${head}`];
  if (schema.properties) {
    const required = new Set(schema.required || []);
    for (const [name, prop] of Object.entries(schema.properties)) {
      const sub = describe(doc, prop, indent + '  ', seen);
      sub[0] = `${indent}  ${name}${required.has(name) ? '' : '?'}: ${sub[0].trimStart()}`;
      lines.push(...sub);
    }
  }
  if (schema.items) {
    const sub = describe(doc, schema.items, indent + '  ', seen);
    sub[0] = `${indent}  items: ${sub[0].trimStart()}`;
    lines.push(...sub);
  }
  for (const rule of (own && schema.allOf) || []) lines.push(...describe(doc, rule, indent + '  ', seen));
  return lines;
}

function content(doc, c) {
  return Object.entries(c || {}).flatMap(([type, media]) => [`${type}:`, ...describe(doc, media.schema, '  ')]);
}

fetch('/api/openapi.json').then(r => r.json()).then(doc => {
  const out = [];
  for (const [path, ops] of Object.entries(doc.paths)) {
    for (const [method, op] of Object.entries(ops)) {
      const section = el('section', {}, el('h2', {}, `${method.toUpperCase()} ${path}`));
      if (op.description || op.summary) section.append(el('p', {}, op.description || op.summary));
      if (op.parameters && op.parameters.length) {
        const rows = op.parameters.map(p => el('tr', {},
          el('td', {}, el('code', {}, p.name)), el('td', {}, p.in), el('td', {}, p.required ? 'required' : 'optional'),
          el('td', {}, describe(doc, p.schema).join(' ')), el('td', {}, p.description || '')));
        section.append(el('h3', {}, 'Parameters'), el('table', {}, ...rows));
      }
      if (op.requestBody) {
        section.append(el('h3', {}, `Request body${op.requestBody.required ? '' : ' (optional)'}`),
          el('pre', {}, content(doc, op.requestBody.content).join('\n')));
      }
      section.append(el('h3', {}, 'Responses'));
      for (const [code, resp] of Object.entries(op.responses || {})) {
        const headers = Object.keys(resp.headers || {}).map(h => `header ${h}`);
        section.append(el('p', {}, el('strong', {}, code), ` ${resp.description || ''}`));
        const body = [...headers, ...content(doc, resp.content)];
        if (body.length) section.append(el('pre', {}, body.join('\n')));
      }
      out.push(section);
    }
  }
  document.getElementById('paths').replaceChildren(...out);
});
