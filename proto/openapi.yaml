openapi: 3.0.3
info:
  title: fusiond
  version: 0.1.0
  description: |
    RGB-D scans uploaded frame by frame, reconstructed on the GPU into coloured meshes, and
    mesh-enhancement jobs. JSON everywhere except frame uploads (multipart), mesh bodies and
    downloads. Every error is {"error": {"code", "message"}}: 4xx when the request is at fault,
    5xx when the service is. Unknown JSON fields and query parameters are refused (400).
    Ids are 32 lowercase hex digits; anything else in an id position is 400 invalid_id.
    Any route may also answer, before its body is read: 401/403 (tokens), 413 payload_too_large
    (a Content-Length, or a chunked body as it grows, over --max-body-mb), 415
    unsupported_media_type (a form-encoded body: the message names the types that work), 503 busy
    (request bodies in memory at their cap) or too_many_connections (over --max-connections),
    429 too_many_connections_from_address (over --max-connections-per-address from one client
    address; Retry-After: 1, the connection is closed); and 408 request_timeout (headers not
    within --header-timeout, a body slower than --min-rate-kib), 431 headers_too_large (request
    line and headers over 64 KiB or 100 lines), 405 method_not_allowed (with Allow), 400
    invalid_id or unknown_parameter, 500 internal and 503 store_unavailable. x-common-responses
    lists these statuses; each route documents its own. Invalid UTF-8 in a path, parameter or
    body is a 4xx; echoed in a message it is replaced by U+FFFD.
x-common-responses: [400, 401, 403, 405, 408, 413, 415, 429, 431, 500, 503]
servers:
  - url: http://127.0.0.1:8080
# With --token-file, /v1/* and /metrics need a bearer token: a read token for GET, a write token
# for everything else (401 unauthorized / invalid_token, 403 forbidden); /healthz, /readyz and
# OPTIONS preflights stay open. Without a token file no security applies.
security:
  - bearer: []
  - {}
paths:
  /v1/scans:
    post:
      summary: Create a scan (state receiving)
      requestBody:
        required: true
        content:
          application/json:
            schema: {$ref: '#/components/schemas/ScanRequest'}
      responses:
        '201': {description: Created, content: {application/json: {schema: {$ref: '#/components/schemas/Scan'}}}}
        '400': {$ref: '#/components/responses/Error'}
        '415': {$ref: '#/components/responses/Error'}
        '507': {description: 'The server''s disk is full (code insufficient_storage); no scan was created', content: {application/json: {schema: {$ref: '#/components/schemas/Error'}}}}
    get:
      summary: List scans in creation order
      parameters:
        - {name: state, in: query, schema: {$ref: '#/components/schemas/State'}}
        - {name: limit, in: query, schema: {type: integer, minimum: 1, maximum: 1000, default: 100}}
        - {name: after, in: query, description: id of the last scan of the previous page, schema: {type: string}}
      responses:
        '200':
          description: A page; `next` is the `after` of the next page, null on the last
          content:
            application/json:
              schema:
                type: object
                properties:
                  scans: {type: array, items: {$ref: '#/components/schemas/Scan'}}
                  next: {type: string, nullable: true}
        '400': {$ref: '#/components/responses/Error'}
        '404': {description: 'No record with the id given as after', content: {application/json: {schema: {$ref: '#/components/schemas/Error'}}}}
  /v1/scans/{id}:
    parameters: [{$ref: '#/components/parameters/Id'}]
    get:
      summary: A scan's state, progress and (when done) statistics
      responses:
        '200': {description: The scan, content: {application/json: {schema: {$ref: '#/components/schemas/Scan'}}}}
        '400': {$ref: '#/components/responses/Error'}
        '404': {$ref: '#/components/responses/Error'}
    delete:
      summary: Delete a scan with its frames and outputs (a running job stops)
      responses:
        '204': {description: Deleted}
        '404': {$ref: '#/components/responses/Error'}
  /v1/scans/{id}/frames:
    parameters: [{$ref: '#/components/parameters/Id'}]
    post:
      summary: Upload one frame (acknowledged only once durable on disk)
      requestBody:
        required: true
        content:
          multipart/form-data:
            schema:
              type: object
              required: [depth]
              properties:
                depth: {type: string, format: binary, description: 16-bit greyscale PNG of the scan's width x height}
                color: {type: string, format: binary, description: PNG or JPEG registered to depth, same size}
                timestamp: {type: number, description: seconds (default the time of receipt)}
                pose: {type: string, description: 16 numbers row-major camera-to-world (blank/comma separated or a JSON array); required when options.poses is given}
      responses:
        '202':
          description: Stored
          content:
            application/json:
              schema: {type: object, properties: {id: {type: string}, frames: {type: integer}}}
        '400': {description: 'invalid_image, wrong_size, invalid_field, unknown_field', content: {application/json: {schema: {$ref: '#/components/schemas/Error'}}}}
        '404': {$ref: '#/components/responses/Error'}
        '409': {description: The scan no longer receives frames, content: {application/json: {schema: {$ref: '#/components/schemas/Error'}}}}
        '413': {description: Body over the server's limit, content: {application/json: {schema: {$ref: '#/components/schemas/Error'}}}}
        '415': {$ref: '#/components/responses/Error'}
        '507': {description: 'The server''s disk is full (code insufficient_storage); nothing of this request was stored', content: {application/json: {schema: {$ref: '#/components/schemas/Error'}}}}
  /v1/scans/{id}/stream:
    parameters: [{$ref: '#/components/parameters/Id'}]
    post:
      summary: Upload many frames in one (chunked) request, in the format of proto/frame-stream.md
      description: |
        Read as it arrives and group-committed (files durable, then one transaction per batch).
        Frames received whole before an error or a broken connection are kept, a partial frame
        is dropped; every answer carries frames_received (this request) and frames (the scan's
        total), and GET /v1/scans/{id} says how many the scan holds after a break.
      requestBody:
        required: true
        content:
          application/vnd.fusiond.frame-stream: {schema: {type: string, format: binary}}
          application/octet-stream: {schema: {type: string, format: binary}}
      responses:
        '200':
          description: The end marker was read and every frame stored
          content:
            application/json:
              schema: {type: object, properties: {id: {type: string}, frames_received: {type: integer}, frames: {type: integer}}}
        '400': {description: 'bad_stream, bad_frame_header, truncated_stream, invalid_image, wrong_size (with frames_received, frames)', content: {application/json: {schema: {$ref: '#/components/schemas/Error'}}}}
        '401': {$ref: '#/components/responses/Error'}
        '403': {$ref: '#/components/responses/Error'}
        '404': {$ref: '#/components/responses/Error'}
        '409': {description: The scan no longer receives frames, content: {application/json: {schema: {$ref: '#/components/schemas/Error'}}}}
        '413': {description: A frame over --max-frame-mb (code frame_too_large), content: {application/json: {schema: {$ref: '#/components/schemas/Error'}}}}
        '415': {$ref: '#/components/responses/Error'}
        '503': {description: 'More than --max-streams streams at once (code too_many_streams, Retry-After: 1)', content: {application/json: {schema: {$ref: '#/components/schemas/Error'}}}}
        '507': {description: 'The server''s disk is full (code insufficient_storage); frames received whole before it are kept (frames_received, frames)', content: {application/json: {schema: {$ref: '#/components/schemas/Error'}}}}
  /v1/scans/{id}/finish:
    parameters: [{$ref: '#/components/parameters/Id'}]
    post:
      summary: Stop receiving and queue the reconstruction job
      responses:
        '202': {description: Queued, content: {application/json: {schema: {$ref: '#/components/schemas/Scan'}}}}
        '404': {$ref: '#/components/responses/Error'}
        '409': {description: Not receiving, or no frames, content: {application/json: {schema: {$ref: '#/components/schemas/Error'}}}}
  /v1/scans/{id}/retry:
    parameters: [{$ref: '#/components/parameters/Id'}]
    post:
      summary: Queue a failed scan's reconstruction again (attempts, error and stats cleared)
      responses:
        '202': {description: Queued, content: {application/json: {schema: {$ref: '#/components/schemas/Scan'}}}}
        '404': {$ref: '#/components/responses/Error'}
        '409': {description: The scan is not failed, content: {application/json: {schema: {$ref: '#/components/schemas/Error'}}}}
  /v1/scans/{id}/cancel:
    parameters: [{$ref: '#/components/parameters/Id'}]
    post:
      summary: Cancel a receiving, queued or running scan
      responses:
        '200': {description: Cancelled, content: {application/json: {schema: {$ref: '#/components/schemas/Scan'}}}}
        '404': {$ref: '#/components/responses/Error'}
        '409': {$ref: '#/components/responses/Error'}
  /v1/scans/{id}/mesh:
    parameters:
      - {$ref: '#/components/parameters/Id'}
      - {$ref: '#/components/parameters/Format'}
      - {name: variant, in: query, description: 'default: enhanced when the scan asked for enhancement, else raw', schema: {type: string, enum: [raw, enhanced]}}
    get:
      summary: The mesh of a done scan
      responses:
        '200': {description: The mesh, content: {model/ply: {}, model/obj: {}, model/off: {}, model/stl: {}, model/gltf-binary: {}}}
        '404': {description: No such scan, or no enhanced variant, content: {application/json: {schema: {$ref: '#/components/schemas/Error'}}}}
        '409': {description: Not done (code not_done), content: {application/json: {schema: {$ref: '#/components/schemas/Error'}}}}
  /v1/scans/{id}/trajectory:
    parameters: [{$ref: '#/components/parameters/Id'}]
    get:
      summary: The poses frames were fused at, TUM format (t tx ty tz qx qy qz qw); while the scan is open and fused live, the poses so far
      responses:
        '200': {description: Trajectory, content: {text/plain: {}}}
        '404': {$ref: '#/components/responses/Error'}
        '409': {$ref: '#/components/responses/Error'}
  /v1/scans/{id}/preview.png:
    parameters:
      - {$ref: '#/components/parameters/Id'}
      - {name: kind, in: query, schema: {type: string, enum: [normals, color], default: normals}}
      - {name: If-None-Match, in: header, description: an ETag of an earlier answer, schema: {type: string}}
    get:
      summary: The model raycast from the last camera. While the scan is open (or its job runs) and fused live, the live preview at half the frames' size, refreshed a few times a second at most and cached between refreshes
      responses:
        '200':
          description: PNG
          headers:
            ETag: {description: the image's entity tag, schema: {type: string}}
            Cache-Control: {description: no-cache (revalidate with If-None-Match), schema: {type: string}}
          content: {image/png: {}}
        '304': {description: Unchanged since the ETag in If-None-Match}
        '404': {$ref: '#/components/responses/Error'}
        '409': {description: 'Not done, and no live preview yet (code not_done)', content: {application/json: {schema: {$ref: '#/components/schemas/Error'}}}}
  /v1/meshes:
    post:
      summary: Queue an enhancement job on an uploaded mesh
      parameters:
        - {name: subdivide, in: query, schema: {type: integer, minimum: 0, maximum: 3}}
        - {name: omega, in: query, schema: {type: number, minimum: 0, maximum: 0.125}}
        - {name: smooth, in: query, schema: {type: string, enum: [none, isotropic, anisotropic]}}
        - {name: iterations, in: query, schema: {type: integer, minimum: 1, maximum: 1000}}
        - {name: equalize, in: query, schema: {type: string, enum: [none, global, adaptive]}}
        - {name: name, in: query, schema: {type: string}}
      requestBody:
        required: true
        description: PLY, OFF, OBJ or STL, told by Content-Type (model/ply, model/obj, model/off, model/stl) or by content
        content: {application/octet-stream: {}}
      responses:
        '201': {description: Queued, content: {application/json: {schema: {$ref: '#/components/schemas/MeshJob'}}}}
        '400': {description: 'invalid_mesh, invalid_parameter, invalid_field, unknown_parameter', content: {application/json: {schema: {$ref: '#/components/schemas/Error'}}}}
        '413': {$ref: '#/components/responses/Error'}
        '415': {$ref: '#/components/responses/Error'}
        '507': {$ref: '#/components/responses/Error'}
    get:
      summary: List mesh jobs (same parameters as GET /v1/scans); the array is `meshes`
      responses:
        '200': {description: A page}
        '404': {description: 'No record with the id given as after', content: {application/json: {schema: {$ref: '#/components/schemas/Error'}}}}
  /v1/meshes/{id}:
    parameters: [{$ref: '#/components/parameters/Id'}]
    get:
      summary: A mesh job
      responses:
        '200': {description: The job, content: {application/json: {schema: {$ref: '#/components/schemas/MeshJob'}}}}
        '404': {$ref: '#/components/responses/Error'}
    delete:
      summary: Delete a mesh job and its files
      responses:
        '204': {description: Deleted}
        '404': {$ref: '#/components/responses/Error'}
  /v1/meshes/{id}/mesh:
    parameters: [{$ref: '#/components/parameters/Id'}, {$ref: '#/components/parameters/Format'}]
    get:
      summary: The enhanced mesh of a done job
      responses:
        '200': {description: The mesh}
        '404': {$ref: '#/components/responses/Error'}
        '409': {$ref: '#/components/responses/Error'}
  /v1/meshes/{id}/retry:
    parameters: [{$ref: '#/components/parameters/Id'}]
    post:
      summary: Queue a failed mesh job again (attempts, error and stats cleared)
      responses:
        '202': {description: Queued, content: {application/json: {schema: {$ref: '#/components/schemas/MeshJob'}}}}
        '404': {$ref: '#/components/responses/Error'}
        '409': {description: The job is not failed, content: {application/json: {schema: {$ref: '#/components/schemas/Error'}}}}
  /v1/meshes/{id}/cancel:
    parameters: [{$ref: '#/components/parameters/Id'}]
    post:
      summary: Cancel a queued or running mesh job
      responses:
        '200': {description: Cancelled}
        '404': {$ref: '#/components/responses/Error'}
        '409': {$ref: '#/components/responses/Error'}
  /v1/devices:
    get:
      summary: Attached Kinect v1 cameras (libusb discovery; an empty list when none)
      responses:
        '200':
          description: The cameras; `live_scan` is the id of the scan one is streaming, else null
          content:
            application/json:
              schema:
                type: object
                properties:
                  devices:
                    type: array
                    items:
                      type: object
                      properties:
                        kind: {type: string, enum: [kinect]}
                        model: {type: string, description: '1414, 1473, K4W'}
                        usb_id: {type: string, example: '045e:02ae'}
                        serial: {type: string}
                        live_scan: {type: string, nullable: true}
  /v1/devices/kinect/scans:
    post:
      summary: Start a live scan from the attached Kinect
      description: |
        Opens the camera, reads its calibration and creates a scan (state receiving, 640x480,
        depth_scale 1000, depth registered to colour when the device has registration
        parameters). Its frames are stored like uploads until `seconds` pass or `max_frames`
        are stored; then the scan is finished and queued for the pipeline. A camera that fails
        mid-scan (unplugged) ends the scan failed with the reason, keeping the frames stored
        before. Cancel or delete it like any scan to stop early. The body may be empty.
      requestBody:
        content:
          application/json:
            schema:
              type: object
              additionalProperties: false
              properties:
                name: {type: string, default: kinect}
                seconds: {type: number, exclusiveMinimum: 0, maximum: 3600, default: 10}
                max_frames: {type: integer, minimum: 1}
                options: {type: object, description: as ScanRequest.options}
      responses:
        '201': {description: Started, content: {application/json: {schema: {$ref: '#/components/schemas/Scan'}}}}
        '400': {$ref: '#/components/responses/Error'}
        '404': {description: 'no Kinect attached (error code no_device)', content: {application/json: {schema: {$ref: '#/components/schemas/Error'}}}}
        '409': {description: 'the camera is busy with another live scan, or cannot scan (device_busy)', content: {application/json: {schema: {$ref: '#/components/schemas/Error'}}}}
  /:
    get:
      summary: The web dashboard (server/web; three.js under /vendor/)
      responses:
        '200': {description: index.html, content: {text/html: {}}}
        '404': {description: 'No dashboard (--web none)', content: {application/json: {schema: {$ref: '#/components/schemas/Error'}}}}
  /healthz:
    get:
      security: []
      summary: The process is alive
      responses: {'200': {description: '{"status": "ok"}'}}
  /readyz:
    get:
      security: []
      summary: A Vulkan context is up and the store takes writes (after a write failed for a full disk, not until 4 MiB are free again)
      responses:
        '200': {description: '{"status": "ready", "device"}'}
        '503': {$ref: '#/components/responses/Error'}
  /metrics:
    get:
      summary: Prometheus text format
      description: |
        fusiond_jobs{kind,state}, fusiond_frames_ingested_total, fusiond_frame_bytes_ingested_total,
        fusiond_bytes_stored, fusiond_stage_seconds{stage} (summary), fusiond_jobs_finished_total{state},
        fusiond_http_requests_total{method,code}, fusiond_connections_refused_total{reason: per_address, total},
        fusiond_workers_busy, fusiond_device_info{name,type,driver}.
      responses: {'200': {description: Metrics, content: {text/plain: {}}}}
components:
  securitySchemes:
    bearer: {type: http, scheme: bearer, description: 'a line of fusiond --token-file: "write TOKEN" or "read TOKEN"'}
  parameters:
    Id: {name: id, in: path, required: true, schema: {type: string, pattern: '^[0-9a-f]{32}$'}}
    Format: {name: format, in: query, schema: {type: string, enum: [ply, obj, off, stl, glb], default: ply}}
  responses:
    Error:
      description: An error
      content: {application/json: {schema: {$ref: '#/components/schemas/Error'}}}
  schemas:
    Error:
      type: object
      required: [error]
      properties:
        error:
          type: object
          required: [code, message]
          properties:
            code: {type: string, example: wrong_size}
            message: {type: string, example: 'depth: 320x240, the scan is 640x480'}
    State: {type: string, enum: [receiving, queued, running, done, failed, cancelled]}
    Enhance:
      type: object
      additionalProperties: false
      properties:
        subdivide: {type: integer, minimum: 0, maximum: 3, default: 0}
        omega: {type: number, minimum: 0, maximum: 0.125, default: 0.0625}
        smooth: {type: string, enum: [none, isotropic, anisotropic], default: none}
        iterations: {type: integer, minimum: 1, maximum: 1000, default: 10}
        equalize: {type: string, enum: [none, global, adaptive], default: none}
    ScanRequest:
      type: object
      additionalProperties: false
      required: [intrinsics, depth_scale]
      properties:
        name: {type: string, maxLength: 200}
        intrinsics:
          type: object
          additionalProperties: false
          required: [width, height, fx, fy, cx, cy]
          properties:
            width: {type: integer, minimum: 8, maximum: 4096}
            height: {type: integer, minimum: 8, maximum: 4096}
            fx: {type: number, exclusiveMinimum: 0, maximum: 100000}
            fy: {type: number, exclusiveMinimum: 0, maximum: 100000}
            cx: {type: number, minimum: -100000, maximum: 100000}
            cy: {type: number, minimum: -100000, maximum: 100000}
        depth_scale: {type: number, exclusiveMinimum: 0, maximum: 1000000, description: raw depth units per metre (TUM 5000, Kinect mm 1000)}
        options:
          type: object
          additionalProperties: false
          properties:
            voxel_size_m: {type: number, minimum: 0.0005, maximum: 0.5, default: 0.01}
            volume: {type: string, enum: [hashed, dense], default: hashed, description: "hashed: blocks of 8^3 voxels in a GPU hash table, unbounded, memory following the surface; dense: one grid of volume_size_m^3"}
            volume_size_m: {type: number, minimum: 0.01, maximum: 100, description: "cube side: optional bounds of the hashed volume (voxels outside are not fused), the dense grid's size (default 3; at most 1024 voxels per axis)"}
            volume_origin_m: {type: array, items: {type: number}, minItems: 3, maxItems: 3, description: "world position of that cube's minimum corner; default: centred on the first camera's optical axis, 0.4 m in front of it"}
            max_gpu_memory_mb: {type: integer, minimum: 0, maximum: 1048576, default: 0, description: "device memory of the hashed volume (0: half the device's); past it, blocks far from the camera are swapped to host memory"}
            max_host_memory_mb: {type: integer, minimum: 0, maximum: 4194304, default: 4096, description: "host memory for swapped blocks; the job fails with a message naming the budget only when both are full"}
            truncation_m: {type: number, minimum: 0, maximum: 2, default: 0, description: "0 = four voxels; else at least two voxels"}
            min_depth_m: {type: number, minimum: 0, maximum: 20, default: 0.2}
            max_depth_m: {type: number, exclusiveMinimum: 0, maximum: 20, default: 4, description: above min_depth_m}
            poses: {type: string, enum: [icp, given], default: icp}
            enhance: {$ref: '#/components/schemas/Enhance'}
    Scan:
      type: object
      properties:
        id: {type: string}
        name: {type: string}
        state: {$ref: '#/components/schemas/State'}
        progress: {type: number, minimum: 0, maximum: 1}
        stage: {type: string, description: 'queued, starting, integrating, meshing, enhancing, writing, done'}
        frames: {type: integer}
        attempts: {type: integer, description: times a worker started the job (a crash retries it, at most --max-attempts)}
        error: {type: string}
        stats: {type: object, description: 'the reconstruction statistics (stats.json of fusion reconstruct); with options.enhance on a coloured mesh, stats.enhance.histograms holds the 256-bin intensity histograms {bins, before, after}; stats.live {fused_live, frames_read_live, frames_read_by_job} says how much was fused while the scan uploaded'}
        streaming: {type: boolean, description: a frame stream holds the scan now}
        live: {$ref: '#/components/schemas/LiveFusion'}
        intrinsics: {type: object}
        depth_scale: {type: number, exclusiveMinimum: 0, maximum: 1000000}
        options: {type: object}
        created: {type: string, format: date-time}
        updated: {type: string, format: date-time}
    LiveFusion:
      type: object
      nullable: true
      description: 'The live fusion of an open scan (null when it has none: fusion off, the scan over, or before the daemon first polled it). Frames are fused only once stored and acknowledged; after a restart the state is rebuilt from the stored frames.'
      properties:
        state: {type: string, enum: [waiting, fusing, up to date, stopped], description: 'waiting: no slot or GPU memory free yet (see waiting_for); stopped: fusion failed (error), the job redoes it after finish'}
        frames_received: {type: integer}
        frames_read: {type: integer, description: frames taken from the store (fused, lost, corrupt)}
        frames_fused: {type: integer}
        frames_lost: {type: integer, description: frames tracking lost}
        frames_corrupt: {type: integer}
        frames_waiting: {type: integer, description: received but not read yet}
        lag_s: {type: number, description: how long the oldest waiting frame has waited (0 when none waits)}
        last_frame_lag_s: {type: number, description: from the last fused frame being stored (within the daemon's poll interval) to its fusion}
        tracking: {type: string, description: the last frame's outcome (fused, or why tracking lost it)}
        last_inlier_fraction: {type: number}
        fusion_s: {type: number, description: GPU thread time spent on the scan so far}
        preview: {type: boolean, description: a live preview is available}
        path: {type: array, items: {type: array, items: {type: number}}, description: camera positions so far (world x y z), at most 512 (evenly thinned)}
        waiting_for: {type: string}
        error: {type: string}
    MeshJob:
      type: object
      properties:
        id: {type: string}
        name: {type: string}
        state: {$ref: '#/components/schemas/State'}
        progress: {type: number}
        stage: {type: string}
        enhance: {$ref: '#/components/schemas/Enhance'}
        error: {type: string}
        stats: {type: object}
        created: {type: string, format: date-time}
        updated: {type: string, format: date-time}
