// A gRPC-Web connection to a holoplan server, and the frame conversions a Unity client needs.
//
// HoloLens apps cannot speak HTTP/2 gRPC, so the channel uses gRPC-Web over HTTP/1.1
// (Grpc.Net.Client.Web); the server answers gRPC-Web on its normal port. The sample uses unary
// RPCs and Execute's server stream, both of which gRPC-Web supports.
//
// Frames: a UNITY_LEFT_HANDED session sends Unity coordinates as they are (the server converts
// them on entry). What comes back in the BASE frame (candidate waypoints) is mapped to Unity
// world coordinates here, through the session's calibration: Calibrate answers base_from_world
// in the server's right-handed version of the world frame, so
//   unity = ToUnity(R^-1 * (base - t)),  with right-handed (a, b, c) -> Unity (-b, c, a).
// Robot-moving RPCs (Execute, CommandGripper, ClearFaults) need the operator token when the server
// has one: pass OperatorHeaders as the call's headers, e.g.
//   connection.Client.Execute(request, headers: connection.OperatorHeaders);
// Stop and EmergencyStop never need it. Serve TLS (--tls-cert/--tls-key) and use an https URL
// whenever a token travels beyond a lab network.
// Execute over gRPC-Web needs the Heartbeat dead-man signal: HTTP/1.1 has no keepalive pings, so
// the server stops the arm when a running execution's session has sent no Heartbeat for its
// timeout (3 s by default). ExecuteAsync below sends one every 400 ms while the stream runs; a
// frozen or crashed app stops sending, and the arm stops.
// This file has no UnityEngine dependency, so it builds in HoloplanUnity.csproj.

using System;
using System.Net.Http;
using System.Threading;
using System.Threading.Tasks;
using Grpc.Core;
using Grpc.Net.Client;
using Grpc.Net.Client.Web;
using Holoplan.V1;

namespace Holoplan.Unity
{
    /// <summary>A channel and client for one holoplan server, over gRPC-Web.</summary>
    public sealed class HoloplanConnection : IDisposable
    {
        private readonly GrpcChannel channel;

        /// <summary>The generated client (Holoplan.V1.HoloPlan.HoloPlanClient).</summary>
        public HoloPlan.HoloPlanClient Client { get; }

        /// <summary>
        /// `authorization: Bearer TOKEN` for robot-moving calls; empty when no token was given
        /// (a server without a token needs none).
        /// </summary>
        public Metadata OperatorHeaders { get; }

        /// <summary>
        /// Connects to <paramref name="serverUrl"/>, e.g. http://192.168.1.20:50051, with the
        /// server's operator token if it has one (HOLOPLAN_TOKEN on the server).
        /// </summary>
        public HoloplanConnection(string serverUrl, string operatorToken = null)
        {
            OperatorHeaders = new Metadata();
            if (!string.IsNullOrEmpty(operatorToken))
            {
                OperatorHeaders.Add("authorization", "Bearer " + operatorToken);
            }
            // GrpcWeb (binary), not GrpcWebText: the server accepts both, binary is smaller.
            var handler = new GrpcWebHandler(GrpcWebMode.GrpcWeb, new HttpClientHandler());
            channel = GrpcChannel.ForAddress(serverUrl, new GrpcChannelOptions
            {
                HttpHandler = handler,
                MaxReceiveMessageSize = 4 * 1024 * 1024, // the server's message limit
            });
            Client = new HoloPlan.HoloPlanClient(channel);
        }

        /// <inheritdoc/>
        public void Dispose() => channel.Dispose();

        /// <summary>How often ExecuteAsync sends Heartbeat: well inside the 1 s contract.</summary>
        public static readonly TimeSpan HeartbeatPeriod = TimeSpan.FromMilliseconds(400);

        /// <summary>
        /// Runs Execute, calling <paramref name="onProgress"/> for each progress message, and sends
        /// Heartbeat for the request's session every <see cref="HeartbeatPeriod"/> until the stream
        /// ends. Returns the last progress; an aborted execution throws the RpcException the server
        /// ended the stream with (ABORTED, its message says why).
        /// </summary>
        public async Task<ExecuteProgress> ExecuteAsync(
            ExecuteRequest request, Action<ExecuteProgress> onProgress, CancellationToken cancel = default)
        {
            request.Heartbeat = true; // the server needs it over gRPC-Web anyway; say so
            using var beating = CancellationTokenSource.CreateLinkedTokenSource(cancel);
            var heartbeat = BeatAsync(request.SessionId, beating.Token);
            ExecuteProgress last = null;
            try
            {
                using var call = Client.Execute(request, headers: OperatorHeaders, cancellationToken: cancel);
                while (await call.ResponseStream.MoveNext(cancel).ConfigureAwait(false))
                {
                    last = call.ResponseStream.Current;
                    onProgress?.Invoke(last);
                }
                return last;
            }
            finally
            {
                beating.Cancel();
                try { await heartbeat.ConfigureAwait(false); } catch (OperationCanceledException) { }
            }
        }

        private async Task BeatAsync(string sessionId, CancellationToken stop)
        {
            var request = new HeartbeatRequest { SessionId = sessionId };
            while (!stop.IsCancellationRequested)
            {
                try
                {
                    await Client.HeartbeatAsync(request, deadline: DateTime.UtcNow.AddSeconds(1),
                        cancellationToken: stop).ConfigureAwait(false);
                }
                catch (RpcException)
                {
                    // One lost beat is no stop; the Execute stream reports a stop if it comes.
                }
                await Task.Delay(HeartbeatPeriod, stop).ConfigureAwait(false);
            }
        }

        /// <summary>A WORLD-frame pose from Unity coordinates (left-handed, y up).</summary>
        public static Pose WorldPose(double x, double y, double z, double qw, double qx, double qy, double qz)
        {
            return new Pose
            {
                PositionM = new Vector3 { X = x, Y = y, Z = z },
                Orientation = new Quaternion { W = qw, X = qx, Y = qy, Z = qz },
                Frame = Frame.World,
            };
        }
    }

    /// <summary>
    /// world_from_base for drawing BASE-frame results in Unity: the inverse of a Calibrate
    /// answer's base_from_world, composed with the right-handed -> Unity conversion.
    /// </summary>
    public readonly struct BaseToUnity
    {
        // base_from_world rotation (w, x, y, z) and translation, right-handed.
        private readonly double w, x, y, z, tx, ty, tz;

        /// <summary>From a Calibrate answer's report.</summary>
        public BaseToUnity(CalibrationReport report)
        {
            var p = report.BaseFromWorld.PositionM ?? new Vector3();
            var q = report.BaseFromWorld.Orientation ?? new Quaternion { W = 1 };
            double n = Math.Sqrt(q.W * q.W + q.X * q.X + q.Y * q.Y + q.Z * q.Z);
            w = q.W / n; x = q.X / n; y = q.Y / n; z = q.Z / n;
            tx = p.X; ty = p.Y; tz = p.Z;
        }

        /// <summary>A BASE-frame point, metres, in Unity world coordinates.</summary>
        public (float X, float Y, float Z) Point(Vector3 baseM)
        {
            // world_rh = R^T (base - t): rotate by the conjugate quaternion.
            double px = baseM.X - tx, py = baseM.Y - ty, pz = baseM.Z - tz;
            // v' = v + 2 q_v x (q_v x v + w' v), with q' = (w, -x, -y, -z).
            double qx = -x, qy = -y, qz = -z;
            double cx = qy * pz - qz * py + w * px;
            double cy = qz * px - qx * pz + w * py;
            double cz = qx * py - qy * px + w * pz;
            double a = px + 2 * (qy * cz - qz * cy);
            double b = py + 2 * (qz * cx - qx * cz);
            double c = pz + 2 * (qx * cy - qy * cx);
            // Right-handed (a, b, c) -> Unity (-b, c, a), the inverse of (x, y, z) -> (z, -x, y).
            return ((float)-b, (float)c, (float)a);
        }
    }
}
