// A gRPC-Web connection to a holoplan server, and the frame conversions a Unity client needs.
//
// HoloLens apps cannot speak HTTP/2 gRPC, so the channel uses gRPC-Web over HTTP/1.1
// (Grpc.Net.Client.Web); the server answers gRPC-Web on its normal port. The sample uses unary
// RPCs and Execute's server stream, both of which gRPC-Web supports.
//
// Frames: a UNITY_LEFT_HANDED session sends Unity coordinates as they are (the server converts
// them on entry), and asks for answers in the same coordinates: `OutputFrame = Frame.World` on
// PlanCandidates/StreamCandidates (waypoints), Preview (link poses), GetRobotState and
// WatchRobot (the tool pose). The server applies the inverse of the calibration and of the
// handedness map, so a WORLD answer is a Unity world pose as it is (see UnityPose below); no
// client-side inverse calibration. WORLD needs a calibrated session (FAILED_PRECONDITION
// otherwise). Only link-local geometry (GetRobotModel's shapes, in the robot's right-handed
// link frames) needs the fixed handedness map, UnityLocal below.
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

        /// <summary>
        /// The arm's model (link frames and collision shapes) of the session; it never changes in
        /// a session, so ask once (cache it by its Digest).
        /// </summary>
        public async Task<RobotModelInfo> RobotModelAsync(string sessionId)
        {
            var answer = await Client.GetRobotModelAsync(new GetRobotModelRequest { SessionId = sessionId })
                .ResponseAsync.ConfigureAwait(false);
            return answer.Model;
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
    /// What a Unity client does with the poses a UNITY_LEFT_HANDED session answers in WORLD: they
    /// are Unity coordinates already (position as is; Unity's Quaternion(x, y, z, w) of the
    /// quaternion), and the geometry of GetRobotModel, given in the robot's right-handed link
    /// frames, mapped into the Unity local frames of those links.
    /// </summary>
    public static class UnityPose
    {
        /// <summary>A WORLD answer's position, Unity coordinates (metres).</summary>
        public static (float X, float Y, float Z) Position(Pose world)
        {
            RequireWorld(world);
            var p = world.PositionM ?? new Vector3();
            return ((float)p.X, (float)p.Y, (float)p.Z);
        }

        /// <summary>A WORLD answer's rotation, as Unity's (x, y, z, w).</summary>
        public static (float X, float Y, float Z, float W) Rotation(Pose world)
        {
            RequireWorld(world);
            var q = world.Orientation ?? new Quaternion { W = 1 };
            return ((float)q.X, (float)q.Y, (float)q.Z, (float)q.W);
        }

        private static void RequireWorld(Pose pose)
        {
            if (pose.Frame != Frame.World)
            {
                throw new ArgumentException(
                    $"a {pose.Frame} pose: ask for OutputFrame = Frame.World to get Unity coordinates");
            }
        }

        /// <summary>
        /// A link-local offset (right-handed link frame, metres, e.g. LinkShape.LinkFromShape's
        /// position) in the Unity local frame of that link's WORLD pose: (x, y, z) -> (-y, z, x),
        /// the same fixed map the server applies to WORLD poses (no calibration involved).
        /// </summary>
        public static (float X, float Y, float Z) LocalPosition(Vector3 link)
        {
            return ((float)-link.Y, (float)link.Z, (float)link.X);
        }

        /// <summary>
        /// A link-local rotation (w, x, y, z) in the Unity local frame of that link, as Unity's
        /// (x, y, z, w): (w, x, y, z) -> (w, y, -z, -x).
        /// </summary>
        public static (float X, float Y, float Z, float W) LocalRotation(Quaternion link)
        {
            var q = link ?? new Quaternion { W = 1 };
            return ((float)q.Y, (float)-q.Z, (float)-q.X, (float)q.W);
        }

        /// <summary>
        /// A box's half extents along its right-handed local (x, y, z) as lengths along its Unity
        /// local (x, y, z): Unity's x is the box's -y, y its z, z its x.
        /// </summary>
        public static (float X, float Y, float Z) LocalHalfExtents(Vector3 halfExtents)
        {
            return ((float)halfExtents.Y, (float)halfExtents.Z, (float)halfExtents.X);
        }
    }
}
