// A Unity/HoloLens sample MonoBehaviour: opens a UNITY_LEFT_HANDED session, calibrates from
// hologram/robot point pairs, sends the start and goal holograms and the obstacle holograms
// (WORLD frame, Unity coordinates as they are), plans candidates with their waypoints answered
// in WORLD too (Unity coordinates: drawn as they come) and draws each as a LineRenderer. Attach
// HologramMotionReporter to let the operator pick a path by dragging it, and RobotGhostView to
// see the arm.
//
// Needs HoloplanUnity.dll and its dependencies in Assets/Plugins (see README.md).

using System.Collections.Generic;
using System.Threading.Tasks;
using Holoplan.Unity;
using Holoplan.V1;
using UnityEngine;
using PbQuaternion = Holoplan.V1.Quaternion;
using PbVector3 = Holoplan.V1.Vector3;

/// <summary>One calibration target: a hologram the operator aligned with a known robot point.</summary>
[System.Serializable]
public struct CalibrationTarget
{
    /// <summary>The aligned hologram (its position is the world point).</summary>
    public Transform hologram;
    /// <summary>The same point in the robot base frame, metres (right-handed, z up).</summary>
    public UnityEngine.Vector3 baseM;
}

/// <summary>Plans around box holograms and draws the candidate paths.</summary>
public sealed class CandidatePathsView : MonoBehaviour
{
    [Tooltip("The holoplan server, e.g. http://192.168.1.20:50051 (gRPC-Web on the same port).")]
    public string serverUrl = "http://127.0.0.1:50051";
    [Tooltip("At least 3 (better 4+) holograms aligned with known robot points.")]
    public List<CalibrationTarget> calibration = new List<CalibrationTarget>();
    [Tooltip("The gripper's start pose hologram.")]
    public Transform start;
    [Tooltip("The gripper's goal pose hologram.")]
    public Transform goal;
    [Tooltip("Obstacle holograms; each needs a BoxCollider giving its size.")]
    public List<BoxCollider> obstacles = new List<BoxCollider>();
    [Tooltip("How many candidate paths to plan.")]
    public int candidates = 4;
    [Tooltip("RRT* iterations per candidate. 500 re-plans 8 candidates within a 60 fps frame on " +
             "a 2-core server; 0 asks for the server's default (4,000: paths about 0.5% shorter, " +
             "about 5 frames).")]
    public int iterations = 500;
    public Material lineMaterial;
    public float lineWidth = 0.005f;

    /// <summary>The open connection (null before Start).</summary>
    public HoloplanConnection Connection { get; private set; }
    /// <summary>The session id.</summary>
    public string SessionId { get; private set; }
    /// <summary>The last plan.</summary>
    public PlanCandidatesResponse Plan { get; private set; }
    /// <summary>The drawn paths, by candidate id.</summary>
    public Dictionary<string, LineRenderer> Lines { get; } = new Dictionary<string, LineRenderer>();

    private async void Start()
    {
        Connection = new HoloplanConnection(serverUrl);
        try
        {
            await OpenAndCalibrate();
            var ghost = GetComponent<RobotGhostView>();
            if (ghost != null)
            {
                _ = ghost.FollowTool(); // the real tool's pose, WORLD, as the arm moves
            }
            await PlanAndDraw();
        }
        catch (Grpc.Core.RpcException e)
        {
            // The status names the RPC's offending field, e.g. "start.orientation: must have norm 1".
            Debug.LogError($"holoplan: {e.StatusCode}: {e.Status.Detail}");
        }
    }

    private void OnDestroy()
    {
        if (Connection != null && SessionId != null)
        {
            _ = Connection.Client.CloseSessionAsync(new CloseSessionRequest { SessionId = SessionId }).ResponseAsync;
        }
        Connection?.Dispose();
    }

    private static PbVector3 Vec(UnityEngine.Vector3 v) => new PbVector3 { X = v.x, Y = v.y, Z = v.z };

    private static Pose WorldPose(Transform t)
    {
        UnityEngine.Vector3 p = t.position;
        UnityEngine.Quaternion q = t.rotation;
        return HoloplanConnection.WorldPose(p.x, p.y, p.z, q.w, q.x, q.y, q.z);
    }

    private async Task OpenAndCalibrate()
    {
        var created = await Connection.Client.CreateSessionAsync(new CreateSessionRequest
        {
            Label = "unity sample",
            Handedness = Handedness.UnityLeftHanded,
        });
        SessionId = created.Session.SessionId;
        var request = new CalibrateRequest { SessionId = SessionId };
        foreach (var target in calibration)
        {
            request.PointPairs.Add(new CalibrationPointPair
            {
                WorldM = Vec(target.hologram.position), // Unity coordinates: the server converts
                BaseM = Vec(target.baseM),
            });
        }
        var fit = await Connection.Client.CalibrateAsync(request);
        Debug.Log($"holoplan: calibration v{fit.CalibrationVersion}, rms {fit.Report.RmsM * 1000:F1} mm");
    }

    /// <summary>Sends the scene and the start/goal holograms, plans, and redraws the paths.</summary>
    public async Task PlanAndDraw()
    {
        var scene = new Scene();
        foreach (var box in obstacles)
        {
            Transform t = box.transform;
            UnityEngine.Vector3 half = UnityEngine.Vector3.Scale(box.size, t.lossyScale) * 0.5f;
            var pose = WorldPose(t);
            pose.PositionM = Vec(t.TransformPoint(box.center));
            scene.Obstacles.Add(new Obstacle
            {
                Id = box.name,
                Pose = pose,
                // Half extents are lengths along the box's own axes: no handedness change.
                Box = new Box { HalfExtents = new PbVector3 { X = half.x, Y = half.y, Z = half.z } },
            });
        }
        Plan = await Connection.Client.PlanCandidatesAsync(new PlanCandidatesRequest
        {
            SessionId = SessionId,
            Start = WorldPose(start),
            Goal = WorldPose(goal),
            Scene = scene,
            Candidates = (uint)candidates,
            Iterations = (uint)iterations,
            // Waypoints in Unity coordinates (the server inverts the calibration and handedness).
            OutputFrame = Frame.World,
        });
        Draw();
    }

    private void Draw()
    {
        foreach (var line in Lines.Values)
        {
            Destroy(line.gameObject);
        }
        Lines.Clear();
        foreach (var candidate in Plan.Candidates)
        {
            if (candidate.Status != CandidateStatus.Ok)
            {
                Debug.Log($"holoplan: candidate {candidate.Index}: {candidate.Status}");
                continue;
            }
            var go = new GameObject($"path {candidate.Index} ({candidate.CandidateId})");
            go.transform.SetParent(transform, false);
            var line = go.AddComponent<LineRenderer>();
            // Local points: dragging the path's object drags its line (HologramMotionReporter).
            line.useWorldSpace = false;
            line.material = lineMaterial;
            line.widthMultiplier = lineWidth;
            bool reachable = candidate.Reachability != null
                && candidate.Reachability.IkReachable && candidate.Reachability.ArmClear;
            line.startColor = line.endColor = reachable ? Color.green : Color.red;
            line.positionCount = candidate.Waypoints.Count;
            for (int i = 0; i < candidate.Waypoints.Count; i++)
            {
                // Waypoints come in WORLD: Unity world coordinates as they are.
                var (x, y, z) = UnityPose.Position(candidate.Waypoints[i].Pose);
                line.SetPosition(i, go.transform.InverseTransformPoint(new UnityEngine.Vector3(x, y, z)));
            }
            Lines[candidate.CandidateId] = line;
        }
    }
}
